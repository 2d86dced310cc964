"""References in the repository's text point at things that exist in the repository.

The design the code relies on is ``docs/architecture.md``; code and docs cite its
numbered sections (``docs/architecture.md §3.4``). Every tracked text file is checked
for references to files outside the repository (a design or style file, a path on a
development machine, the paper's source), issue or pull-request numbers, citations of
doc sections that do not exist, doc paths or links to missing files, and dotted names
in code spans (``helipad.ibvs.CameraMount``) that name nothing in the code; the docs and
the README also for code paths that do not exist.
"""

from __future__ import annotations

import ast
import posixpath
import re
import subprocess
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
ARCHITECTURE = "docs/architecture.md"
SELF = Path(__file__).resolve()
#: Files allowed to name a path outside the repository, and why.
OUTSIDE_ALLOWED = {
    "tests/datasets.py": "finds the real-frame data set, data kept outside the repository",
}

# Built from pieces so this file does not match itself.
_OUTSIDE = re.compile(
    "|".join(
        [
            "DESIGN" + r"(\.md|\s+section|\s+intrinsics|'s\b)",
            "STYLE" + r"\.md",
            r"/" + "work/",
            r"\.tex\b",
            r"branch" + r"\s+report",
        ]
    )
)
_ISSUE = re.compile(
    r"\b(issues?|tickets?|pull\s+requests?|PRs?)\s*#\s*\d+|\b(issues?|tickets?)\s+\d+|\bissues/\d+",
    re.IGNORECASE,
)
# A bare GitHub reference such as "#12" (not "owner/repo#12", an ARSDK id "#1-0-2" or
# a colour).
_BARE_NUMBER_REF = re.compile(r"(?<![\w#/&-])#\d{1,5}(?![\w.-])")
_SECTION_CITE = re.compile(r"(?:((?:[\w.-]+/)*[\w.-]+\.md)\s*)?§\s*(\d+(?:\.\d+)*)")
_HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*$")
_NUMBERED = re.compile(r"^(\d+(?:\.\d+)*)\.?\s")
_LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
_DOC_PATH = re.compile(r"(?<![\w./-])docs/[\w.-]+\.md")
_CODE_SPAN = re.compile(r"`([^`]+)`")
_DOTTED = re.compile(r"(?<![\w/.-])((?:helipad|services|schemas)(?:\.\w+)+)")
# A path in the code's folders: a file (with a suffix) or a folder (a trailing "/"); a
# key such as "helipad/bebop1/cmd/land" has neither.
_CODE_PATH = re.compile(
    r"(?<![\w./<-])((?:helipad|services|schemas|config|tests|docker)/[\w./*-]*[\w*]/?)"
)


def tracked_text_files() -> list[Path]:
    """Tracked text files, binaries skipped (the working tree when git is not available)."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z"], cwd=REPO, capture_output=True, check=True, timeout=30
        ).stdout.decode()
        names = [n for n in out.split("\0") if n]
    except (OSError, subprocess.SubprocessError):
        names = [
            str(p.relative_to(REPO))
            for p in REPO.rglob("*")
            if not any(s.startswith(".") for s in p.relative_to(REPO).parts)
        ]
    files = [REPO / n for n in names]
    return [f for f in files if f.is_file() and f.resolve() != SELF and _is_text(f)]


def _is_text(path: Path) -> bool:
    data = path.read_bytes()
    if b"\0" in data:
        return False
    try:
        data.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True


def slug(title: str) -> str:
    """The anchor GitHub gives a heading."""
    text = re.sub(r"[^\w\- ]", "", title.strip().lower())
    return text.replace(" ", "-")


def headings(markdown: str) -> list[str]:
    """Heading titles of a markdown text, outside fenced code blocks."""
    titles, fenced = [], False
    for line in markdown.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        m = None if fenced else _HEADING.match(line)
        if m:
            titles.append(m.group(2))
    return titles


def section_numbers(markdown: str) -> set[str]:
    """The section numbers of a document's numbered headings ("3", "3.4", ...)."""
    numbers = set()
    for title in headings(markdown):
        m = _NUMBERED.match(title)
        if m:
            numbers.add(m.group(1))
    return numbers


def _top_names(body: list[ast.stmt]) -> dict[str, ast.AST]:
    """Names bound by a module's or class's statements (through ``if`` and ``try``)."""
    names: dict[str, ast.AST] = {}
    for node in body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names[node.name] = node
        elif isinstance(node, ast.Assign):
            for target in node.targets:
                for n in ast.walk(target):
                    if isinstance(n, ast.Name):
                        names[n.id] = node
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names[node.target.id] = node
        elif isinstance(node, ast.Import | ast.ImportFrom):
            for alias in node.names:
                names[(alias.asname or alias.name).split(".")[0]] = node
        elif isinstance(node, ast.If | ast.Try):
            names.update(_top_names(node.body + node.orelse))
            for handler in getattr(node, "handlers", []):
                names.update(_top_names(handler.body))
    return names


@cache
def _module_names(path: Path) -> dict[str, ast.AST]:
    return _top_names(ast.parse(path.read_text(encoding="utf-8")).body)


def dotted_name_exists(name: str, root: Path = REPO) -> bool:
    """Whether ``pkg.module.Name.attr`` names a module of ``root`` and what it defines.

    Read from the source (nothing is imported): the longest prefix that is a module,
    then a name it binds, then a class's own attribute. Past what the source shows
    (an inherited or imported name's attributes) the name is taken as existing.
    """
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        base = root.joinpath(*parts[:i])
        module = next(
            (f for f in (base.with_suffix(".py"), base / "__init__.py") if f.is_file()), None
        )
        if module is None:
            continue
        rest = parts[i:]
        if not rest:
            return True
        node = _module_names(module).get(rest[0])
        if node is None:
            return False
        if len(rest) == 1 or not isinstance(node, ast.ClassDef):
            return True
        return rest[1] in _top_names(node.body) or bool(node.bases)
    return False


@dataclass
class Context:
    """What the checks look things up in: sections per doc, paths, dotted names."""

    sections: Callable[[str], set[str] | None]
    exists: Callable[[str], bool]
    dotted: Callable[[str], bool] = field(default=lambda name: True)


def _cited_doc(path: str, named: str | None) -> str | None:
    """The repository path of the document a § citation in ``path`` names.

    A doc may cite itself with a bare ``§N``, and another doc by a path relative to
    its own folder; anything else names the document from the repository root.
    """
    is_doc = path.endswith(".md")
    if named is None:
        return path if is_doc and path.startswith("docs/") else None
    if is_doc and not named.startswith("docs/"):
        return posixpath.normpath(posixpath.join(posixpath.dirname(path), named))
    return named


def problems(path: str, text: str, ctx: Context) -> list[str]:
    """What is wrong with the references in one file's ``text`` (``path`` from the repo root)."""
    found = []
    is_doc = path.endswith(".md")
    for n, line in enumerate(text.splitlines(), start=1):
        where = f"{path}:{n}: {line.strip()}"
        if _OUTSIDE.search(line) and path not in OUTSIDE_ALLOWED:
            found.append(f"{where}  (a file outside the repository: cite docs/architecture.md)")
        if _ISSUE.search(line) or _BARE_NUMBER_REF.search(line):
            found.append(f"{where}  (issue number)")
        for m in _SECTION_CITE.finditer(line):
            doc = _cited_doc(path, m.group(1))
            if doc is None:
                found.append(f"{where}  (§{m.group(2)} of which document? cite docs/X.md §N)")
                continue
            numbers = ctx.sections(doc)
            if numbers is None:
                found.append(f"{where}  ({doc} does not exist)")
            elif m.group(2) not in numbers:
                found.append(f"{where}  ({doc} has no §{m.group(2)})")
        for doc in _DOC_PATH.findall(line):
            if not ctx.exists(doc):
                found.append(f"{where}  ({doc} does not exist)")
        for span in _CODE_SPAN.findall(line):
            for name in _DOTTED.findall(span):
                # In code, "helipad.CameraImage" may be a wire or logger name: only
                # module.module.name references are checked there.
                if (is_doc or name.count(".") >= 2) and not ctx.dotted(name):
                    found.append(f"{where}  ({name} is not in the code)")
        if not is_doc:
            continue
        for target in _LINK.findall(line):
            if re.match(r"[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
                continue
            resolved = (Path(path).parent / target.split("#", 1)[0]).as_posix()
            if not ctx.exists(resolved):
                found.append(f"{where}  (link to missing {target})")
        for code_path in _CODE_PATH.findall(line):
            if not (code_path.endswith("/") or Path(code_path).suffix):
                continue  # a key expression, not a path
            if not ctx.exists(code_path):
                found.append(f"{where}  ({code_path} does not exist)")
    return found


def _exists(relative: str) -> bool:
    target = (REPO / relative).resolve()
    if REPO.resolve() not in (target, *target.parents):
        return False  # outside the repository
    if "*" in relative:
        return any(REPO.glob(relative))
    return target.exists()


@cache
def _sections(doc: str) -> set[str] | None:
    path = REPO / doc
    return section_numbers(path.read_text(encoding="utf-8")) if path.is_file() else None


REPOSITORY = Context(_sections, _exists, dotted_name_exists)
# For the checker's own tests: docs/architecture.md with sections 1, 3 and 3.4.
FAKE = Context(
    lambda doc: {"1", "3", "3.4"} if doc == ARCHITECTURE else None, _exists, dotted_name_exists
)


def test_architecture_has_numbered_sections():
    numbers = _sections(ARCHITECTURE)
    assert numbers is not None and {str(k) for k in range(1, 8)} <= numbers, numbers


def test_every_reference_in_the_repository_resolves():
    found = []
    for f in tracked_text_files():
        rel = f.relative_to(REPO).as_posix()
        found += problems(rel, f.read_text(encoding="utf-8", errors="replace"), REPOSITORY)
    assert not found, "\n".join(found)


def test_architecture_names_every_key_role_and_process_that_exists():
    from schemas.keys import KEYS
    from schemas.link import LINK_ROLES

    text = (REPO / ARCHITECTURE).read_text(encoding="utf-8")
    names = {spec.name for spec in KEYS}
    missing = [n for n in sorted(names) if f"`{n}`" not in text]
    missing += [r.name for r in LINK_ROLES if f"`{r.name}`" not in text]
    assert not missing, f"docs/architecture.md does not name {missing}"
    cited = set(re.findall(r"`((?:camera|cmd|ibvs|bridge|sim)/[a-z_]+)`", text))
    assert cited <= names, f"not in the key table: {sorted(cited - names)}"
    processes = re.findall(r"^\| `(\w+)` \| (?:air|ground)", text, re.MULTILINE)
    assert len(processes) >= 6, processes
    absent = [p for p in processes if not (REPO / "services" / p / "__main__.py").is_file()]
    assert not absent, f"processes without a services/<name>/__main__.py: {absent}"


def test_anchor_links_into_architecture_exist():
    anchors = {slug(t) for t in headings((REPO / ARCHITECTURE).read_text(encoding="utf-8"))}
    found = []
    for f in tracked_text_files():
        if f.suffix != ".md":
            continue
        for target in _LINK.findall(f.read_text(encoding="utf-8")):
            file_part, _, anchor = target.partition("#")
            if file_part.endswith("architecture.md") and anchor and anchor not in anchors:
                found.append(f"{f.relative_to(REPO)}: {target}")
    assert not found, found


@pytest.mark.parametrize(
    ("line", "kind"),
    [
        ("see " + "DESIGN" + " section 3", "outside the repository"),
        ("the contract is in " + "DESIGN" + ".md", "outside the repository"),
        ("as " + "STYLE" + ".md says", "outside the repository"),
        ("data in /" + "work/shared/datasets", "outside the repository"),
        ("paper/helipad-ibvs-paper" + ".tex section 5", "outside the repository"),
        ("figures: see the branch" + " report", "outside the repository"),
        ("as asked in issue 14", "issue number"),
        ("fixed in #12", "issue number"),
        ("see PR #7", "issue number"),
        ("see docs/architecture.md §42 for that", "has no §42"),
        ("see docs/nothing-here.md §1", "does not exist"),
        ("the gate (§5)", "of which document"),
        ("see docs/nothing-here.md", "does not exist"),
        ("[a link](docs/nothing-here.md)", "link to missing"),
        ("[outside](../../etc/passwd)", "link to missing"),
        ("the module helipad/nothing_here.py", "does not exist"),
        ("`helipad.gone.Thing` does it", "is not in the code"),
    ],
)
def test_the_checks_catch_each_kind_of_bad_reference(line, kind):
    found = problems("README.md", line, FAKE)
    assert any(kind in p for p in found), found


@pytest.mark.parametrize(
    "line",
    [
        "frames (docs/architecture.md §3.4)",
        "PCMD = _d(  # #1-0-2, the ARSDK id",
        "(opencv/opencv#4777)",
        "helipad certs issue DIR air --role air",
        "[the Bebop guide](docs/flying-a-bebop.md)",
        "[a site](https://zenoh.io)",
        "the pad model (helipad/pad.py), the routers (config/*-router.json5)",
        "every key is `helipad/<vehicle>/<name>`; `helipad.ibvs.CameraMount`",
        "## 3. Frames",
        "send `helipad/bebop1/cmd/takeoff` from on board",
    ],
)
def test_the_checks_pass_good_references(line):
    assert problems("README.md", line, FAKE) == []


def test_a_doc_may_cite_its_own_sections_bare_and_a_sibling_by_its_name():
    assert problems(ARCHITECTURE, "the gate (§3.4)", FAKE) == []
    assert problems(ARCHITECTURE, "the gate (§9)", FAKE) != []
    assert problems("docs/pads.md", "the range (architecture.md §3.4)", FAKE) == []
    assert problems("docs/pads.md", "the range (architecture.md §9)", FAKE) != []
    assert problems("helipad/pad.py", "the range (architecture.md §3.4)", FAKE) != []


def test_code_checks_dotted_names_of_three_parts():
    assert problems("helipad/x.py", "see ``helipad.gone.Thing``", FAKE) != []
    assert problems("helipad/x.py", "schema ``helipad.CameraImage``", FAKE) == []
    assert problems("docs/x.md", "schema `helipad.CameraImage`", FAKE) != []


def test_dotted_names_are_read_from_the_source():
    assert dotted_name_exists("helipad.camera")
    assert dotted_name_exists("helipad.camera.BEBOP2")
    assert dotted_name_exists("schemas.keys.KeySpec.crosses_link")
    assert not dotted_name_exists("helipad.camera.NO_SUCH_CAMERA")
    assert not dotted_name_exists("schemas.link.LinkRole.no_such_field")
    assert not dotted_name_exists("helipad.no_such_module")


def test_numbered_headings_and_slugs():
    text = "# Title\n## 3. Timing\n### 3.4 Latency budget\n```\n## 9. in code\n```\n"
    assert section_numbers(text) == {"3", "3.4"}
    assert slug("3. Frames and units") == "3-frames-and-units"


def test_architecture_shows_the_service_table_as_printed():
    from schemas.io import table_text

    text = (REPO / ARCHITECTURE).read_text(encoding="utf-8")
    assert f"```\n{table_text()}\n```" in text, (
        "docs/architecture.md §8.1: paste the output of python -m schemas.io"
    )
