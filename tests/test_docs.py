"""Every Markdown file that the repository names must exist in the repository.

What is scanned. Every file that git tracks (``git ls-files``) and that is text, i.e. has no NUL
byte: Python, Markdown, TOML, text and C files, and scripts such as ``.ci/run``. Untracked files
and anything under ``.venv/`` are not scanned.

What counts as a reference. Any token that ends in ``.md``, made of letters, digits, ``_``,
``-``, ``.`` and ``/``: a path in prose or in backticks, or the target of a Markdown link. An
``#anchor`` after the name is ignored. A name followed by ``.`` and another word character (as
in ``x.md.bak``) is not a Markdown name. Besides these, each bare stem in ``BARE_STEMS`` counts
as a reference to the Markdown file of that stem. The former out-of-repository FMI notes were cited by their stem alone, without
``.md``. Upper-case INTERFACE and MODEL are not bare stems: they are ordinary words, and
tests/test_fmus.py has a constant called ``INTERFACE``.

How a name resolves. A name resolves when git tracks a file, present in the working tree, at
one of:

1. the repository root joined with the name;
2. ``docs/`` joined with the name;
3. the folder of the citing file joined with the name (``../`` is allowed).

The comparison is case-sensitive. So ``model.md`` resolves to docs/model.md, and a path such
as ``benchmarks/README.md`` resolves to that folder's README. An upper-case name does not
resolve to a lower-case file. An absolute path (``/…`` or ``~/…``) never resolves, since no
machine's paths are part of the repository. A new file counts only once it has been
``git add``-ed.

What is not checked:

- Names inside a URL: anything from ``scheme://`` (``https://``, ``file://``, …) or ``www.`` up to
  the next space, quote, bracket or parenthesis. A URL points into another project, and that
  project's files cannot be checked offline. Our own files must be cited by a relative path,
  never by a URL.
- The file names in ``NOT_REPO_FILES``. The code writes them at run time, or they are
  placeholders in usage text. Each entry gives its reason.

On failure the message lists every name that does not resolve, as ``file:line: name``.

The second part of this file holds docs/interface.md to the Python API: every parameter of
``cosim.run``, ``cosim.compare``, ``cosim.sweep``, ``cosim.tune`` and ``cosim.run_system`` stands in the call
that the page writes out for it, with the same default, and the page names no parameter the
function does not have.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path, PurePosixPath

import pytest

from conftest import missing_tool

ROOT = Path(__file__).resolve().parents[1]

#: Names that are not repository files, with the reason.
NOT_REPO_FILES = {
    "compare.md": "written by `python -m cosim compare` into --out (cosim/__init__.py)",
    "FILE.md": "placeholder in the usage line of build_fmus.py (--doc FILE.md)",
    "summary.md": "written by `python -m cosim sweep` into --out (docs/interface.md §13)",
}

#: Stems that count as a reference to their Markdown file even without the extension.
BARE_STEMS = ("FMI" "_NOTES",)   # split so that this file does not cite it

_MD = ".md"
_NAME = re.compile(r"(?<![\w./\-~])((?:/|~/)?(?:\.\.?/)*[\w\-]+(?:[./][\w\-]+)*\.md)"
                   r"(?!\.?[\w\-])")
_BARE = re.compile(r"(?<![\w./\-])(" + "|".join(map(re.escape, BARE_STEMS))
                   + r")(?![\w\-]|\.md)")
_URL = re.compile(r"(?:\b[A-Za-z][A-Za-z0-9+.\-]*://|\bwww\.)[^\s<>\"'`()\[\]]*")


def references(text: str) -> list:
    """[(line number, name)] of the Markdown names in ``text``, URLs left out.

    A bare stem from BARE_STEMS is returned with the extension added.
    """
    return [(number, name) for number, _, name in _references(text)]


def _references(text: str) -> list:
    """[(line number, as written, name)]; lines are split on newlines only, as editors count."""
    found = []
    for number, line in enumerate(text.split("\n"), start=1):
        line = _URL.sub(lambda m: " " * len(m.group(0)), line)
        hits = [(m.start(), m.group(1), m.group(1)) for m in _NAME.finditer(line)]
        hits += [(m.start(), m.group(1), m.group(1) + _MD) for m in _BARE.finditer(line)]
        found += [(number, written, name) for _, written, name in sorted(hits)]
    return found


def candidates(name: str, citing: str) -> list:
    """The repository paths (POSIX, relative to the root) that ``name`` may stand for."""
    out = []
    if name.startswith(("/", "~")):
        return out              # an absolute path is never a repository file
    for base in (PurePosixPath("."), PurePosixPath("docs"), PurePosixPath(citing).parent):
        parts = []
        for part in (base / name).parts:
            if part == "..":
                if not parts:
                    break       # leaves the repository: not a candidate
                parts.pop()
            elif part != ".":
                parts.append(part)
        else:
            if parts:
                path = "/".join(parts)
                if path not in out:
                    out.append(path)
    return out


def dangling(files: dict, tracked: set) -> list:
    """["file:line: name"] for every reference in ``files`` ({path: text}) that resolves to no
    path in ``tracked``."""
    problems = []
    for path in sorted(files):
        for line, written, name in _references(files[path]):
            if PurePosixPath(name).name in NOT_REPO_FILES:
                continue
            if not any(c in tracked for c in candidates(name, path)):
                shown = name if written == name else f"{written} (that is, {name})"
                problems.append(f"{path}:{line}: {shown}")
    return problems


def _tracked_files() -> list:
    # Skips only for a missing tool (git) or a tree that is not a checkout; a slow git (a
    # loaded machine) is waited for, and a git that fails otherwise fails the test.
    git = shutil.which("git")
    if git is None:
        missing_tool("git is not on PATH: the tracked files cannot be listed")
    if not (ROOT / ".git").exists():
        pytest.skip(f"{ROOT} is not a git checkout (no .git): no tracked files to check")
    out = subprocess.run([git, "-C", str(ROOT), "ls-files", "-z"], capture_output=True,
                         check=True, timeout=600).stdout
    paths = [p for p in out.decode("utf-8", "surrogateescape").split("\0") if p]
    return [p for p in paths if not p.startswith(".venv/") and (ROOT / p).is_file()]


def _text_files(paths: list) -> dict:
    texts = {}
    for path in paths:
        data = (ROOT / path).read_bytes()
        if b"\0" not in data:
            texts[path] = data.decode("utf-8", "replace")
    return texts


def test_every_markdown_file_named_in_the_repository_exists():
    paths = _tracked_files()
    files = _text_files(paths)
    assert files, "no tracked text file found"
    assert any(references(t) for t in files.values()), "the scanner found no reference at all"
    problems = dangling(files, set(paths))
    assert not problems, (f"{len(problems)} reference(s) to Markdown files that are not in "
                          "the repository:\n" + "\n".join(problems))


# --- the rule itself, on made-up text (names are assembled so that this file cites nothing)

def md(stem: str) -> str:
    return stem + _MD


TRACKED = {"README.md", "docs/model.md", "docs/interface.md", "benchmarks/README.md",
           "cosim/cli.py", "tests/test_x.py"}


@pytest.mark.parametrize("name, citing", [
    (md("README"), "cosim/cli.py"),                   # root
    (md("docs/model"), "cosim/cli.py"),               # path from the root
    (md("model"), "cosim/cli.py"),                    # bare name found in docs/
    (md("./docs/interface"), "cosim/cli.py"),
    (md("benchmarks/README"), "docs/model.md"),       # a folder's README
    (md("README"), "benchmarks/bench.py"),            # the citing file's folder (and the root)
    (md("../README"), "benchmarks/bench.py"),         # relative to the citing file
])
def test_names_that_resolve(name, citing):
    assert references(f"see {name}, and more") == [(1, name)]
    assert dangling({citing: f"see {name}"}, TRACKED) == []


@pytest.mark.parametrize("text, expected", [
    (md("MODEL") + " §4", [md("MODEL")]),              # case-sensitive: no docs/model.md
    ("(" + md("INTER" "FACE") + ", Errors)", [md("INTER" "FACE")]),
    ("the notes (" + BARE_STEMS[0] + ": issue #228)", [BARE_STEMS[0]]),
    ("docs/" + md("results") + ")", ["docs/" + md("results")]),
    (md("../../outside"), [md("../../outside")]),     # leaves the repository
    ("cat /tmp/elsewhere/" + md("NOTES"), ["/tmp/elsewhere/" + md("NOTES")]),   # absolute
    ("~/" + md("notes"), ["~/" + md("notes")]),
])
def test_names_that_do_not_resolve(text, expected):
    problems = dangling({"tests/test_x.py": text}, TRACKED)
    assert [p.split(": ", 1)[1].split(" (that is, ")[0] for p in problems] == expected
    assert all(p.startswith("tests/test_x.py:1: ") for p in problems)


@pytest.mark.parametrize("text", [
    "https://github.com/other/project/blob/main/" + md("README"),
    "[their notes](https://example.org/docs/" + md("CHANGES") + "#v2)",
    "<http://www.example.org/" + md("x") + ">",
    "www.example.org/" + md("INSTALL"),
    "git clone file:///srv/repo/" + md("NOTES") + " here",
    "args.out / '" + md("compare") + "'",              # written at run time
    "--doc " + md("FILE"),                             # placeholder
    "all *" + _MD + " files",                           # a glob has no name
    md("model") + ".bak and " + md("model") + "x",     # not Markdown names
    BARE_STEMS[0] + "_EXTRA, MY_" + BARE_STEMS[0],     # other identifiers
])
def test_text_that_is_not_a_reference(text):
    assert dangling({"tests/test_x.py": text}, TRACKED) == []


def test_anchor_and_line_numbers():
    text = "one\n[x](" + md("interface") + "#8-exit-statuses)\nthree " + md("nowhere")
    assert references(text) == [(2, md("interface")), (3, md("nowhere"))]
    citing = md("docs/a")
    assert dangling({citing: text}, TRACKED) == [f"{citing}:3: " + md("nowhere")]


# --- docs/interface.md and the Python API ------------------------------------------------------

def _documented_call(text: str, name: str) -> dict:
    """{parameter: default text or None} of the first ``name(...)`` call written in ``text``
    whose arguments span lines as the page writes them (prose between code spans is joined)."""
    start = re.search(rf"(?<![\w.]){re.escape(name)}\(", text)
    assert start, f"docs/interface.md writes no {name}(...) call"
    depth, i = 1, start.end()
    while depth:
        depth += {"(": 1, ")": -1}.get(text[i], 0)
        i += 1
    inner = re.sub(r"`\s*`?|\n", " ", text[start.end():i - 1])
    params, depth, part = {}, 0, ""
    for ch in inner + ",":
        if ch == "," and depth == 0:
            key, eq, default = part.strip().partition("=")
            if key:
                params[key.strip()] = default.strip() if eq else None
            part = ""
            continue
        depth += {"(": 1, "[": 1, "{": 1, ")": -1, "]": -1, "}": -1}.get(ch, 0)
        part += ch
    return params


@pytest.mark.parametrize("call", ["cosim.run", "cosim.compare", "cosim.sweep", "run_system",
                                  "cosim.run_ssp", "cosim.tune"])
def test_every_public_keyword_is_documented(call):
    import inspect

    import cosim

    function = getattr(cosim, call.rpartition(".")[2])
    text = (ROOT / "docs" / "interface.md").read_text(encoding="utf-8")
    documented = _documented_call(text, call)
    actual = inspect.signature(function).parameters
    missing = [n for n in actual if n not in documented]
    extra = [n for n in documented if n not in actual]
    assert not missing and not extra, (f"docs/interface.md's {call}(...) lacks {missing} and "
                                       f"names {extra}, which {call} does not have")
    for name, param in actual.items():
        if param.default is inspect.Parameter.empty:
            continue
        default = documented[name]
        assert default is not None, f"{call}: docs/interface.md gives {name} no default"
        assert eval(default, {"cosim": cosim}) == param.default, \
            f"{call}: docs/interface.md says {name}={default}, the code {param.default!r}"


def test_the_call_reader_reads_what_it_is_given():
    text = "`f(a, b=1, c=(1, 2),\n  d=None)` and later `f(x)`"
    assert _documented_call(text, "f") == {"a": None, "b": "1", "c": "(1, 2)", "d": "None"}
