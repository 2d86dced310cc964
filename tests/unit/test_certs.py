"""``helipad certs``: a CA, certificates by role, and what broken input gets."""

from __future__ import annotations

import stat
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from services.cli import main
from services.common import certs


@pytest.fixture(scope="module")
def ca_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("certs") / "ca"
    certs.init_ca(d)
    certs.issue(d, "gs1", "ground", hosts=("192.168.42.10", "ground.local"))
    return d


def test_a_certificate_names_its_role_as_common_name_and_is_signed_by_the_ca(ca_dir):
    cert = certs.load_cert(ca_dir / "gs1.pem")
    assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "ground"
    cert.verify_directly_issued_by(certs.load_cert(ca_dir / "ca.pem"))
    usages = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH} <= set(usages)
    hosts = certs.show(ca_dir)[1].hosts
    assert {"localhost", "127.0.0.1", "192.168.42.10", "ground.local"} == set(hosts)


def test_private_keys_are_0600(ca_dir):
    for key in ("ca.key", "gs1.key"):
        assert stat.S_IMODE((ca_dir / key).stat().st_mode) == 0o600


def test_show_lists_subject_role_expiry_and_flags_a_foreign_certificate(ca_dir, tmp_path):
    other = tmp_path / "other"
    certs.init_ca(other)
    certs.issue(other, "intruder", "operator")
    d = tmp_path / "mixed"
    d.mkdir()
    for name in ("ca.pem", "gs1.pem"):
        (d / name).write_bytes((ca_dir / name).read_bytes())
    (d / "intruder.pem").write_bytes((other / "intruder.pem").read_bytes())
    infos = {i.name: i for i in certs.show(d)}
    assert infos["ca"].is_ca and infos["ca"].role is None
    assert infos["gs1"].role == "ground" and infos["gs1"].signed_by_ca
    assert "CN=ground" in infos["gs1"].subject and infos["gs1"].not_after.year >= 2026
    assert infos["intruder"].role == "operator" and not infos["intruder"].signed_by_ca


def test_nothing_is_overwritten_without_force(ca_dir):
    key_before = (ca_dir / "gs1.key").read_bytes()
    with pytest.raises(certs.CertError, match="--force"):
        certs.issue(ca_dir, "gs1", "ground")
    with pytest.raises(certs.CertError, match="--force"):
        certs.init_ca(ca_dir)
    assert (ca_dir / "gs1.key").read_bytes() == key_before


def test_force_replaces_a_certificate(tmp_path):
    certs.init_ca(tmp_path / "c")
    certs.issue(tmp_path / "c", "v", "viewer")
    before = (tmp_path / "c" / "v.key").read_bytes()
    certs.issue(tmp_path / "c", "v", "viewer", force=True)
    assert (tmp_path / "c" / "v.key").read_bytes() != before
    assert stat.S_IMODE((tmp_path / "c" / "v.key").stat().st_mode) == 0o600


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["issue", "{d}", "x", "--role", "pilot"], "unknown role 'pilot'"),
        (["issue", "{d}/missing", "x", "--role", "air"], "no directory"),
        (["issue", "{d}", "../x", "--role", "air"], "name must be"),
        (["issue", "{d}", "x", "--role", "air", "--host", "no spaces"], "host must be"),
        (["issue", "{d}", "x", "--role", "air", "--days", "0"], "days must be"),
        (["show", "{d}/missing"], "no directory"),
        (["init", "{d}/no/such/parent"], "no directory"),
        (["show", "{corrupt}"], "not a readable PEM certificate"),
    ],
)
def test_broken_input_gets_one_line_and_exit_2(ca_dir, tmp_path, capsys, argv, message):
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "ca.pem").write_bytes((ca_dir / "ca.pem").read_bytes())
    (corrupt / "bad.pem").write_text("-----BEGIN CERTIFICATE-----\nnot base64\n")
    args = [a.format(d=ca_dir, corrupt=corrupt) for a in argv]
    assert main(["certs", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err


def test_cli_init_issue_show(tmp_path, capsys):
    d = str(tmp_path / "c")
    assert main(["certs", "init", d]) == 0
    assert main(["certs", "issue", d, "drone1", "--role", "air"]) == 0
    capsys.readouterr()
    assert main(["certs", "show", d, "--json"]) == 0
    import json

    rows = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert [(r["name"], r["role"], r["signed_by_ca"]) for r in rows] == [
        ("ca", None, True),
        ("drone1", "air", True),
    ]
