"""``helipad certs init|issue|show``: the link's CA and its certificates (mutual TLS).

``init DIR`` makes a CA (``DIR/ca.pem``, ``DIR/ca.key``); ``issue DIR NAME --role
ROLE`` a certificate whose common name is the role the routers' access control knows it
by (air, ground, operator, viewer), valid for localhost and every ``--host`` (the
address a router holding it is reached at); ``show DIR`` lists each certificate's
subject, role, expiry and whether this CA signed it (``--json`` for one JSON line).
Private keys are written 0600 and never replaced without ``--force``. Exit codes: 0,
2 for bad input (one line on stderr).
"""

from __future__ import annotations

import argparse
import json
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "certs",
        help="make the link's CA and certificates (mutual TLS)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    actions = p.add_subparsers(dest="certs_action", metavar="ACTION", required=True)
    init = actions.add_parser("init", help="make a CA in DIR")
    init.add_argument("dir", metavar="DIR")
    init.add_argument("--force", action="store_true", help="replace an existing CA")
    issue = actions.add_parser("issue", help="issue NAME's certificate, signed by DIR's CA")
    issue.add_argument("dir", metavar="DIR")
    issue.add_argument("name", metavar="NAME", help="file name (DIR/NAME.pem, DIR/NAME.key)")
    issue.add_argument("--role", required=True, help="air, ground, operator or viewer")
    issue.add_argument(
        "--host",
        action="append",
        default=[],
        metavar="HOST",
        help="IP or DNS name this router is reached at (repeatable)",
    )
    issue.add_argument("--days", type=int, default=365, help="validity (default 365)")
    issue.add_argument("--force", action="store_true", help="replace existing files")
    show = actions.add_parser("show", help="subject, role and expiry of DIR's certificates")
    show.add_argument("dir", metavar="DIR")
    show.add_argument("--json", action="store_true", help="one JSON line")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from services.common import certs

    try:
        if args.certs_action == "init":
            out = certs.init_ca(args.dir, force=args.force)
            print(f"CA {out.cert} (key {out.key}, 0600)")
        elif args.certs_action == "issue":
            out = certs.issue(
                args.dir,
                args.name,
                args.role,
                hosts=tuple(args.host),
                days=args.days,
                force=args.force,
            )
            print(f"{args.role} certificate {out.cert} (key {out.key}, 0600)")
        else:
            _show(certs.show(args.dir), args.json)
    except certs.CertError as exc:
        print(f"helipad certs {args.certs_action}: error: {exc}", file=sys.stderr)
        return 2
    return 0


def _show(infos: list, as_json: bool) -> None:
    rows = [
        {
            "name": i.name,
            "subject": i.subject,
            "role": i.role,
            "issuer": i.issuer,
            "not_after": i.not_after.isoformat(),
            "hosts": list(i.hosts),
            "signed_by_ca": i.signed_by_ca,
            "ca": i.is_ca,
        }
        for i in infos
    ]
    if as_json:
        print(json.dumps(rows, sort_keys=True))
        return
    import datetime as dt

    now = dt.datetime.now(dt.UTC)
    for r, info in zip(rows, infos, strict=True):
        role = "CA" if r["ca"] else (r["role"] or "NO ROLE (the routers refuse it)")
        signed = "" if r["signed_by_ca"] else "  NOT SIGNED BY THIS CA"
        signed += "  EXPIRED" if info.not_after <= now else ""
        hosts = f"  hosts {','.join(r['hosts'])}" if r["hosts"] else ""
        print(
            f"{r['name']}: {role}  subject {r['subject']}  expires {r['not_after']}{hosts}{signed}"
        )
