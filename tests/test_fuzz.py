"""Fuzzing the scenario loader and the CLI (issue 8).

Whatever a scenario document holds, `load_scenario` (and building its plant and
controller, as ``validate`` does) either succeeds or raises `UserError` whose text is one
line; ``fsmc-mj validate`` exits 0 or 2 with at most one line on stderr, and a
``fsmc-mj run`` of a bad file writes nothing. The documents are random trees, mutations of
every paper and example scenario (as data and as bytes), alias bombs and hand-picked
hostile inputs. Counts and findings: docs/reliability.md.
"""

from __future__ import annotations

import ast
import contextlib
import copy
import io
import math
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, currently_in_test_context, event, given, settings
from hypothesis import strategies as st

from fsmc_mj import UserError, load_scenario
from fsmc_mj.cli import main
from fsmc_mj.core.scenario import KNOWN_KEYS
from fsmc_mj.core.sim import prepare
from tests.conftest import MODEL_PATH, ROOT, SCENARIOS

PAPER_SEEDS = [p for pattern in ("cgf_*", "cdf_*", "hw_*")
               for p in (SCENARIOS / "paper").glob(f"{pattern}.yaml")]
SEEDS: list[Path] = sorted(PAPER_SEEDS) + sorted((SCENARIOS / "examples").glob("*.yaml"))
SEED_DOCS: dict[str, dict[str, Any]] = {p.name: yaml.safe_load(p.read_text()) for p in SEEDS}

# Example counts: docs/reliability.md quotes them.
FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
CLI_FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # Module scope: hypothesis reruns a test body many times within one fixture instance.
    return tmp_path_factory.mktemp("fuzz")


def outcome(source: Path | dict[str, Any], overrides: list[str] | None = None) -> str:
    """``"ok"`` if the scenario loads and its plant and controller build, ``"error"`` for a
    one-line `UserError`. Any other exception propagates: that is the bug being hunted."""
    try:
        prepare(load_scenario(source, overrides or []))
    except UserError as exc:
        lines = str(exc).splitlines()
        assert len(lines) == 1 and lines[0].strip(), repr(str(exc))
        result = "error"
    else:
        result = "ok"
    if currently_in_test_context():
        event(f"outcome: {result}")  # shown by --hypothesis-show-statistics
    return result


def write(workdir: Path, content: str | bytes, name: str = "fuzz.yaml") -> Path:
    path = workdir / name
    path.write_bytes(content.encode() if isinstance(content, str) else content)
    return path


# ------------------------------------------------------------------ strategies

# Values that reach the validators' edges: the schema's own words, numbers at the limits
# of floats, numbers written as strings, YAML 1.1 spellings.
EDGE_VALUES = [
    "fsmc", "smc", "pd", "gain", "offset", "mixed", "step", "sinusoid", "paper_sinusoid",
    "constant", "none", "joint1", "joint2", "soe", "l1", "gl", "gl_short", "oustaloup",
    "caputo", "difference", "rk4", "euler", "implicitfast", "0.5", "1e6", ".nan", "", "~",
    0, 1, -1, 0.5, 2, 1e308, -1e308, 5e-324, 1e-300, 1e6, 1e8, 10**400, -(10**400),
    math.inf, -math.inf, math.nan, -0.0,
]
SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.floats(),  # NaN, ±inf and subnormals included
    st.text(max_size=12),
    st.sampled_from(EDGE_VALUES),
)
KEYS = st.sampled_from(sorted(KNOWN_KEYS)) | st.text(max_size=10)
TREES = st.recursive(
    SCALARS,
    lambda children: st.lists(children, max_size=4) | st.dictionaries(KEYS, children, max_size=5),
    max_leaves=30,
)


def slots(node: Any) -> Iterator[tuple[Any, Any]]:
    """Every (container, key-or-index) of a parsed document, depth first."""
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for key, value in list(items):
        yield node, key
        if isinstance(value, dict | list):
            yield from slots(value)


def nested(value: Any, depth: int) -> Any:
    for _ in range(depth):
        value = [value]
    return value


def mutate(doc: dict[str, Any], data: st.DataObject) -> None:
    """One mutation at a random place: a wrong type, a removed or unknown key, an edge
    number, a number as a string, deep nesting."""
    container, key = data.draw(st.sampled_from(list(slots(doc))))
    op = data.draw(st.sampled_from(
        ["replace", "edge", "delete", "unknown", "stringify", "nest", "tree"]))
    event(f"mutation: {op}")
    if op == "replace":
        container[key] = data.draw(SCALARS)
    elif op == "edge":
        container[key] = data.draw(st.sampled_from(EDGE_VALUES))
    elif op == "delete":
        del container[key]
    elif op == "unknown":
        target = container if isinstance(container, dict) else doc
        target[data.draw(st.text(min_size=1, max_size=10))] = data.draw(SCALARS)
    elif op == "stringify":
        container[key] = str(container[key])
    elif op == "nest":
        container[key] = nested(container[key], data.draw(st.integers(1, 200)))
    else:
        container[key] = data.draw(TREES)


def mutated_text(data: st.DataObject) -> str:
    """A seed scenario with 1 to 3 structural mutations, dumped back to YAML."""
    doc = copy.deepcopy(SEED_DOCS[data.draw(st.sampled_from(sorted(SEED_DOCS)))])
    for _ in range(data.draw(st.integers(1, 3))):
        if doc:
            mutate(doc, data)
    return yaml.safe_dump(doc, sort_keys=False)


# Byte-level damage: YAML syntax, anchors and tags out of place, NUL, non-UTF-8 bytes.
SNIPPETS = [b"\xff", b"\xfe\xff", b"\xc3", b"\x00", b"\t", b":", b"- ", b"[", b"{", b"}",
            b"&a ", b"*a", b"*nowhere", b"!tag ", b"!!python/object/apply:os.system ", b"!!int ",
            b"!!binary ", b"? ", b"<<: ", b"%YAML 1.1\n", b"---\n", b"...\n", b"'", b'"',
            b"\\", b"\r", b"\xe2\x80\xa8", b"#", b"|", b">"]


def damaged_bytes(data: st.DataObject) -> bytes:
    raw = bytearray(data.draw(st.sampled_from(SEEDS)).read_bytes())
    for _ in range(data.draw(st.integers(1, 3))):
        at = data.draw(st.integers(0, len(raw)))
        op = data.draw(st.sampled_from(["truncate", "insert", "random", "delete", "dup_line"]))
        event(f"damage: {op}")
        if op == "truncate":
            del raw[at:]
        elif op == "insert":
            raw[at:at] = data.draw(st.sampled_from(SNIPPETS))
        elif op == "random":
            raw[at:at] = data.draw(st.binary(min_size=1, max_size=8))
        elif op == "delete":
            del raw[at : at + data.draw(st.integers(1, 40))]
        else:
            lines = bytes(raw).splitlines(keepends=True)
            if lines:
                i = data.draw(st.integers(0, len(lines) - 1))
                raw = bytearray(b"".join([*lines[: i + 1], lines[i], *lines[i + 1 :]]))
    return bytes(raw)


# ------------------------------------------------------------------ the loader


def test_seeds_exist_and_load() -> None:
    # The mutation tests are only as good as their seeds: all present, all valid.
    assert len(SEEDS) >= 9
    assert all(outcome(p) == "ok" for p in SEEDS)


@FUZZ
@given(doc=st.dictionaries(KEYS, TREES, max_size=8) | TREES)
def test_random_trees_as_files(workdir: Path, doc: Any) -> None:
    outcome(write(workdir, yaml.safe_dump(doc)))


@FUZZ
@given(doc=st.dictionaries(KEYS, TREES, max_size=8))
def test_random_trees_as_mappings(doc: dict[str, Any]) -> None:
    outcome(doc)


@FUZZ
@given(data=st.data())
def test_mutated_seed_documents(workdir: Path, data: st.DataObject) -> None:
    outcome(write(workdir, mutated_text(data)))


@FUZZ
@given(data=st.data())
def test_damaged_seed_bytes(workdir: Path, data: st.DataObject) -> None:
    outcome(write(workdir, damaged_bytes(data)))


# `--set KEY=VALUE`: dotted keys of the schema, list indices and junk; values that are
# YAML of every kind, including what broke the loader (see HOSTILE).
OVERRIDE_KEYS = st.lists(
    st.sampled_from(sorted(KNOWN_KEYS)) | st.sampled_from(["0", "1", "99", "-1", ""])
    | st.text(max_size=5), min_size=1, max_size=4).map(".".join)
OVERRIDE_VALUES = st.one_of(
    st.text(max_size=30),
    SCALARS.map(lambda v: yaml.safe_dump(v, default_flow_style=True).removesuffix("\n...\n")),
    TREES.map(lambda v: yaml.safe_dump(v, default_flow_style=True).strip()),
    st.sampled_from(["9" * 5000, "!!int x", "2001-02-30 00:00:00", "&a [*a]", "[" * 5000,
                     "!!python/object/apply:os.system [true]", "!x 1", "{a: 1", "*nowhere"]),
)


@FUZZ
@given(seed=st.sampled_from(SEEDS), key=OVERRIDE_KEYS, value=OVERRIDE_VALUES)
def test_random_overrides(seed: Path, key: str, value: str) -> None:
    outcome(seed, [f"{key}={value}"])


@settings(max_examples=40, deadline=None)
@given(
    levels=st.integers(1, 10),
    fanout=st.integers(1, 10),
    where=st.sampled_from(["description", "faults", "initial", "unknown", "controller"]),
)
def test_alias_expansion_is_bounded(workdir: Path, levels: int, fanout: int, where: str) -> None:
    # "Billion laughs": level i is a list of `fanout` aliases of level i - 1, all inside the
    # value of one key. Small expansions reach that key's validator; big ones must be
    # refused before anything walks the expansion (10 levels of 10 = 10**10 nodes).
    chain = ["&a0 [1.0, 2.0]"]
    chain += [f"&a{i} [{', '.join([f'*a{i - 1}'] * fanout)}]" for i in range(1, levels)]
    value = f"[{', '.join(chain)}]"
    if where == "controller":
        value = f"{{kind: fsmc, fractional: {{options: {{tol: {value}}}}}}}"
    path = write(workdir, f"duration: 1.0\n{where}: {value}\n")
    sizes = [3]  # nodes of each level once expanded: a list and its items
    for _ in range(1, levels):
        sizes.append(1 + fanout * sizes[-1])
    with pytest.raises(UserError) as info:
        prepare(load_scenario(path))
    refused = "more than 100000 nodes" in str(info.value)
    if sum(sizes) > 100_100:
        assert refused, str(info.value)
    elif sum(sizes) < 99_900:
        assert not refused, str(info.value)


SENTINEL = "fsmc-fuzz-sentinel"
GOOD = "name: good\nduration: 1.0\ncontroller: {kind: fsmc, alpha: 0.5}\n"
LAUGHS = "".join(
    f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 9)}]\n" if i else "l0: &l0 [lol]\n"
    for i in range(9)
)

# (id, document, a fragment of the one-line error, or None: it must load)
HOSTILE: list[tuple[str, str | bytes, str | None]] = [
    ("empty", b"", "empty scenario file"),
    ("whitespace only", b" \n\n   \n", "empty scenario file"),
    ("comment only", b"# nothing here\n", "empty scenario file"),
    ("latin-1 comment", b"# caf\xe9\n" + GOOD.encode(), "not UTF-8"),
    ("utf-16", GOOD.encode("utf-16"), "not UTF-8"),
    ("byte order mark", "\ufeff" + GOOD, None),
    ("NUL byte", b"name: a\x00b\nduration: 1\n", "invalid YAML"),
    ("os.system tag", f"{GOOD}x: !!python/object/apply:os.system ['touch {SENTINEL}']\n",
     "invalid YAML"),
    ("os.system root", f"!!python/object/apply:os.system ['touch {SENTINEL}']\n",
     "invalid YAML"),
    ("python/object/new", f"!!python/object/new:os.system ['touch {SENTINEL}']\n",
     "invalid YAML"),
    ("python/name", "duration: !!python/name:os.system\n", "invalid YAML"),
    ("python/module", "duration: !!python/module:os\n", "invalid YAML"),
    ("custom scalar tag", "name: x\nduration: !seconds 1\n", "invalid YAML"),
    ("custom mapping tag", "duration: 1\ncontroller: !fsmc {alpha: 0.5}\n", "invalid YAML"),
    ("billion laughs", "duration: 1\n" + LAUGHS + "description: *l8\n",
     "more than 100000 nodes"),
    ("alias before its anchor", "duration: 1\ndescription: *l8\n" + LAUGHS, "invalid YAML"),
    ("self-referencing alias", "duration: 1\ninitial: &a {q: *a}\n", "nesting is too deep"),
    ("self-referencing list", "duration: 1\ninitial: {q: &a [*a, 1]}\n", "nesting is too deep"),
    ("deep nesting", "duration: " + "[" * 20_000 + "]" * 20_000 + "\n", "too deep"),
    ("anchors reused", GOOD + "initial: {q: &p [0.5, 0.5], qdot: *p}\n", None),
    ("integer of 5000 digits", "duration: " + "9" * 5000 + "\n", "invalid YAML value"),
    ("integer beyond floats", "duration: 1" + "0" * 400 + "\n", "beyond the float range"),
    ("!!int on a float", "duration: !!int 1.5\n", "invalid YAML value"),
    ("!!bool on a word", "duration: 1\ninitial: {from_reference: !!bool maybe}\n",
     "invalid YAML value"),
    ("impossible timestamp", "duration: 2001-02-30 00:00:00\n", "invalid YAML value"),
    ("leap second", "duration: 9999-12-31 23:59:60\n", "invalid YAML value"),
    ("list as a key", "? [duration]\n: 1\n", "a key must be a plain name"),
    ("mapping as a key", "duration: 1\n? {a: 1}\n: 2\n", "a key must be a plain name"),
    ("integer key", "duration: 1\n1: 2\n", "Keys should be strings"),
    ("two documents", GOOD + "---\n" + GOOD, "invalid YAML"),
    ("period of 1e-300 s", "duration: 1.0e-300\ntimestep: 1.0e-300\n", "cannot be built"),
    ("infinite period ratio",
     "duration: 1.0e+5\ntimestep: 1.0e-308\ncontrol_period: 1.0e+300\n", "whole multiple"),
    ("plant variant overflow", GOOD + "plant: {length_scale: 1.0e+300}\n",
     "plant variant cannot be built"),
    ("NUL in the MJCF path", GOOD + 'plant: {model: "a\\0b.xml"}\n', "invalid MJCF path"),
    ("MJCF path too long", GOOD + f"plant: {{model: {'a' * 5000}.xml}}\n", "invalid MJCF path"),
    ("name too long for a log file", GOOD.replace("good", "g" * 201), "at most 200"),
    ("string in a number field", GOOD.replace("0.5", "'0.5'"), "must be a valid number"),
]


@pytest.mark.parametrize(("what", "text", "expected"), HOSTILE, ids=[h[0] for h in HOSTILE])
def test_hostile_documents(workdir: Path, monkeypatch: pytest.MonkeyPatch, what: str,
                           text: str | bytes, expected: str | None) -> None:
    monkeypatch.chdir(workdir)  # where a `touch` that should never run would land
    path = write(workdir, text, "hostile.yaml")
    if expected is None:
        assert outcome(path) == "ok"
    else:
        with pytest.raises(UserError) as info:
            prepare(load_scenario(path))
        assert expected in str(info.value) and len(str(info.value).splitlines()) == 1
    assert not (workdir / SENTINEL).exists()


def test_an_mjcf_that_is_not_utf8_is_one_line(workdir: Path) -> None:
    # MuJoCo compiles it; the log attaches it as text, which used to raise mid-run.
    write(workdir, MODEL_PATH.read_bytes().replace(b"<mujoco", b"<!-- caf\xe9 --><mujoco", 1),
          "latin1.xml")
    path = write(workdir, GOOD + "plant: {model: latin1.xml}\n", "latin1.yaml")
    with pytest.raises(UserError, match=r"latin1.xml: MJCF is not UTF-8 text \(byte \d+\)"):
        prepare(load_scenario(path))


# ------------------------------------------------------------------ the CLI


def cli(*argv: str) -> tuple[int, str, str]:
    """``fsmc-mj ARGV`` in-process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
            pytest.raises(SystemExit) as info:
        main(list(argv))
    code = info.value.code
    return code if isinstance(code, int) else 1, out.getvalue(), err.getvalue()


def assert_one_error_line(code: int, err: str) -> None:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fsmc-mj: error: "), err
    assert "Traceback" not in err


@CLI_FUZZ
@given(data=st.data())
def test_cli_validate_exits_0_or_2_with_one_line(workdir: Path, data: st.DataObject) -> None:
    mutator = data.draw(st.sampled_from([mutated_text, damaged_bytes]))
    path = write(workdir, mutator(data))
    code, out, err = cli("validate", str(path))
    if code == 0:
        assert err == "" and out.startswith("ok: ")
    else:
        assert_one_error_line(code, err)


@CLI_FUZZ
@given(data=st.data())
def test_cli_run_of_a_bad_file_writes_nothing(workdir: Path, data: st.DataObject) -> None:
    path = write(workdir, data.draw(st.sampled_from([mutated_text, damaged_bytes]))(data))
    if outcome(path) == "ok":
        return  # a valid document would run for seconds: the point here is the bad ones
    out = Path(tempfile.mkdtemp(dir=workdir))
    code, _, err = cli("run", str(path), "--out", str(out))
    assert_one_error_line(code, err)
    assert list(out.iterdir()) == []


# A real process: what reaches stderr outside main() (import-time warnings, atexit
# handlers, a crash in the interpreter's shutdown) counts too.
PROCESS_CASES = [
    ("valid", GOOD, 0),
    ("bad YAML", "name: x\nduration: [1.0\n", 2),
    ("bad value", GOOD.replace("0.5", "1.5"), 2),
    ("python tag", f"{GOOD}x: !!python/object/apply:os.system ['touch {SENTINEL}']\n", 2),
]


@pytest.mark.parametrize(("what", "text", "code"), PROCESS_CASES, ids=[c[0] for c in PROCESS_CASES])
def test_validate_in_a_real_process(tmp_path: Path, what: str, text: str, code: int) -> None:
    path = write(tmp_path, text, "s.yaml")
    proc = subprocess.run(
        [sys.executable, "-m", "fsmc_mj.cli", "validate", str(path)],
        capture_output=True, text=True, timeout=120, check=False, cwd=tmp_path,
    )
    assert proc.returncode == code, proc.stderr
    if code == 0:
        assert proc.stderr == "" and proc.stdout.startswith("ok: ")
    else:
        assert_one_error_line(proc.returncode, proc.stderr)
    assert not (tmp_path / SENTINEL).exists()


# ------------------------------------------------------------------ the source

# (module, function) pairs that run code or build objects from their input.
UNSAFE_CALLS = {
    (None, "eval"), (None, "exec"), ("yaml", "unsafe_load"), ("yaml", "full_load"),
    ("yaml", "unsafe_load_all"), ("yaml", "full_load_all"), ("pickle", "load"),
    ("pickle", "loads"), ("marshal", "load"), ("marshal", "loads"),
}
#: fsmc_mj.core.yamlfiles.YamlLoader is a SafeLoader with one more float rule (tested below).
SAFE_LOADERS = {"SafeLoader", "CSafeLoader", "BaseLoader", "YamlLoader"}
UNSAFE_NAMES = {"FullLoader", "UnsafeLoader", "CFullLoader", "CUnsafeLoader"}


def unsafe_uses(source: str) -> list[str]:
    """``line: call`` for each call that evaluates or unpickles, each ``yaml.load`` without
    a safe loader and each mention of an unsafe YAML loader."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute | ast.Name):
            name = node.attr if isinstance(node, ast.Attribute) else node.id
            if name in UNSAFE_NAMES:
                found.append(f"{node.lineno}: {name}")
        if not isinstance(node, ast.Call):
            continue
        func = node.func
        if isinstance(func, ast.Name):
            call = (None, func.id)
        elif isinstance(func, ast.Attribute) and isinstance(func.value, ast.Name):
            call = (func.value.id, func.attr)
        else:
            continue
        if call in UNSAFE_CALLS:
            found.append(f"{node.lineno}: {'.'.join(p for p in call if p)}")
        elif call in (("yaml", "load"), ("yaml", "load_all")):
            loader = [k.value for k in node.keywords if k.arg == "Loader"] + node.args[1:2]
            names = {getattr(x, "attr", getattr(x, "id", None)) for x in loader}
            if not names & SAFE_LOADERS:
                found.append(f"{node.lineno}: yaml.{call[1]} without a safe Loader")
    return found


@pytest.mark.parametrize(("snippet", "flagged"), [
    ("eval(text)", True),
    ("exec(code)", True),
    ("yaml.load(text)", True),
    ("yaml.load(text, Loader=yaml.FullLoader)", True),
    ("yaml.load(text, yaml.Loader)", True),
    ("yaml.unsafe_load(text)", True),
    ("pickle.load(f)", True),
    ("pickle.loads(b)", True),
    ("yaml.load(text, Loader=yaml.SafeLoader)", False),
    ("yaml.safe_load(text)", False),
    ("json.loads(text)", False),
    ("x = 'eval(' + 'exec('", False),
])
def test_the_scanner_finds_what_it_should(snippet: str, flagged: bool) -> None:
    assert bool(unsafe_uses(snippet)) is flagged


def test_the_project_yaml_loader_is_a_safe_loader() -> None:
    import yaml

    from fsmc_mj.core.yamlfiles import YamlLoader, load_yaml

    assert issubclass(YamlLoader, yaml.SafeLoader)
    with pytest.raises(yaml.constructor.ConstructorError):
        load_yaml("!!python/object/apply:os.system ['true']")


def test_no_source_file_evaluates_or_unpickles_input() -> None:
    found = {
        str(path.relative_to(ROOT)): uses
        for path in sorted((ROOT / "src").rglob("*.py"))
        if (uses := unsafe_uses(path.read_text()))
    }
    assert found == {}
