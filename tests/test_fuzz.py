"""Fuzzing: every reader and the machine loader get random bytes and random mutations of valid
files; every outcome is a result or a clear one-line :class:`FeedoptError`, never a traceback.

Two tiers:

* a fast tier (``FAST_EXAMPLES`` per reader and strategy, randomised like any hypothesis test);
* a ``slow`` tier with exactly ``SLOW_EXAMPLES`` examples per reader, derandomised and without
  an example database so that CI is reproducible. It runs by default (deselect with
  ``-m 'not slow'``).

Counts of examples per tier, reader and outcome are kept in :data:`COUNTS`; when the environment
variable ``FEEDOPT_FUZZ_REPORT`` names a file, they are written there as JSON at the end of the
module (with the wall time of each slow test).

The readers are called as the CLI calls them (``feedopt.pipeline.load``): the machine first, then
:func:`feedopt.io.read_toolpath` with the format taken from the file name and the machine's
kinematics, then :func:`feedopt.pipeline.check_compatible`. The machine is loaded once per seed
rather than once per example, to keep the slow tier quick.
"""
from __future__ import annotations

import functools
import json
import math
import os
import random
import re
import shutil
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from feedopt.errors import FeedoptError, InputError
from feedopt.io import read_toolpath
from feedopt.io.common import MAX_COORD_MM
from feedopt.machine import KINEMATICS_AXES, Machine, load_machine, parse_machine
from feedopt.pipeline import check_compatible
from feedopt.toolpath import FEED, RAPID, START, Toolpath

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "samples"
CONFIGS = ROOT / "configs"
SHARED_DATA = ROOT.parent / "shared" / "data"

FAST_EXAMPLES = 200
SLOW_EXAMPLES = 10_000
#: mutation seeds are windows of at most this many lines of a seed file (keeps examples fast;
#: PyYAML is pure Python and takes ~15 ms for a whole 40-line machine file on a slow CPU)
MAX_SEED_LINES = {"csv": 60, "apt": 60, "gcode": 60, "machine": 24}
#: most mutations applied to one seed window
MAX_MUTATIONS = 4
MAX_RANDOM_BYTES = 2048

READERS = ("csv", "apt", "gcode", "machine")
SUFFIX = {"csv": ".csv", "apt": ".apt", "gcode": ".ngc", "machine": ".yaml"}

# -- seeds -----------------------------------------------------------------------------------

#: (seed file, machine config it is read with); shared-data seeds only when present
_SEED_FILES = {
    "csv": [(SAMPLES / "ac5_blade.csv", "thesis-5axis-ac"),
            (SAMPLES / "planar_corners.csv", "thesis-2axis"),
            (SHARED_DATA / "ijms2021_fan_shaped_5axis_toolposes.csv", "thesis-5axis-ac")],
    "apt": [(SAMPLES / "ac5_blade.apt", "thesis-5axis-ac"),
            (SHARED_DATA / "aamorim_telemecanique_tilt_support1_3plus2.apt", "thesis-5axis-ac")],
    "gcode": [(SAMPLES / "ac5_blade.ngc", "thesis-5axis-ac"),
              (SAMPLES / "planar_corners.ngc", "thesis-2axis"),
              (SHARED_DATA / "linuxcnc_boat_xyzbc_trt.ngc", "linuxcnc-xyzbc-trt")],
    "machine": [(p, None) for p in sorted(CONFIGS.glob("*.yaml"))],
}
#: reader -> list of (seed name, seed lines with their endings, machine name)
SEEDS = {
    reader: [(p.name, p.read_bytes().splitlines(keepends=True), m)
             for p, m in files if p.is_file()]
    for reader, files in _SEED_FILES.items()
}
MACHINE_NAMES = sorted(p.stem for p in CONFIGS.glob("*.yaml"))
_MACHINES: dict[str, Machine] = {}


def machine(name: str) -> Machine:
    if name not in _MACHINES:
        _MACHINES[name] = load_machine(CONFIGS / f"{name}.yaml")
    return _MACHINES[name]


# -- mutations -------------------------------------------------------------------------------

_NUMBER = re.compile(rb"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_NUMBER_INT = re.compile(rb"[-+]?\d*")
#: keywords and address letters whose case a mutation may change
_KEYWORD = re.compile(rb"[A-Za-z_]{2,}|[A-Za-z](?=[-+.\d])")
#: what a number may be replaced by: huge, tiny, non-finite, signed zero, empty, letters, junk
NUMBER_TOKENS = [
    b"1e308", b"-1e308", b"1.7976931348623157e308", b"1e999", b"-1e999", b"9" * 400,
    b"9" * 400 + b".0", b"4.9e-324", b"1e-400", b"nan", b"NaN", b"-nan", b".nan", b"inf", b"-inf",
    b"Infinity", b".inf", b"-0", b"-0.0", b"+0", b"0", b"", b" ", b"abc", b"x", b"e", b"E5",
    b"1e", b"1.2.3", b"--1", b"+-1", b"+", b"-", b".", b"0x10", b"1_000", b"1,5", b"1;5",
    b"\xc3\xa9", b"\xff", b"\x00", b"'1'", b"[1, 2]", b"{a: 1}", b"~", b"null", b"true",
    b"12345678901234567890123456789", b"-1", b"1e-9", b"360", b"-360",
    # YAML floats need a dot and a signed exponent; YAML also has dates, tags and hex
    b"1.0e+308", b"-1.0e+308", b"1.0e+300", b"1.0e-300", b"1.0e-320", b"0x" + b"f" * 300,
    b"2001-02-30", b"!!int x", b"!!float x", b"[a]", b"&a [*a]",
    # huge and tiny in plain digits (G-code has no exponents)
    b"9" * 300, b"1" + b"0" * 20, b"0." + b"0" * 330 + b"1", b"1e14", b"1e-14",
]


MUTATIONS = ("delete_line", "duplicate_line", "swap_lines", "flip_byte", "insert_byte",
             "delete_byte", "replace_number", "scale_number", "truncate", "insert_unicode",
             "change_case")
#: characters inserted besides random code points: line breaks other than LF, BOM, controls
SPECIAL_CHARS = ("\r\x0b\x0c\x1c\x85\u2028\u2029\ufeff\x00\x7f\t\u202e\u0301\u00a0\U0001f600"
                 "#$;%()[]{}:,&*!|>'\"")


class HypothesisChoices:
    """Choices drawn from hypothesis (the fast tier: failures shrink to a small edit)."""

    def __init__(self, draw):
        self.draw = draw

    def integer(self, lo: int, hi: int) -> int:
        return self.draw(st.integers(lo, hi))

    def unicode(self) -> str:
        return self.draw(st.text(min_size=1, max_size=8))


class RandomChoices:
    """Choices from ``random.Random(seed)``, the seed drawn by hypothesis (the slow tier: drawing
    every choice through hypothesis costs ~3 ms an example, more than most reads)."""

    def __init__(self, seed: int):
        self.r = random.Random(seed)

    def integer(self, lo: int, hi: int) -> int:
        return self.r.randint(lo, hi)

    def unicode(self) -> str:
        out = []
        for _ in range(self.r.randint(1, 8)):
            if self.r.random() < 0.3:
                out.append(self.r.choice(SPECIAL_CHARS))
            else:
                c = self.r.choice((0x7f, 0x7ff, 0xffff, 0x10ffff))
                c = self.r.randint(0, c)
                out.append(chr(c) if not 0xD800 <= c <= 0xDFFF else "\ufffd")
        return "".join(out)


def _pick(c, seq):
    return seq[c.integer(0, len(seq) - 1)]


def mutate_once(data: bytes, c) -> bytes:
    """One random edit of ``data``."""
    kind = _pick(c, MUTATIONS)
    if kind in ("delete_line", "duplicate_line", "swap_lines"):
        lines = data.splitlines(keepends=True)
        if not lines:
            return data
        i = c.integer(0, len(lines) - 1)
        if kind == "delete_line":
            del lines[i]
        elif kind == "duplicate_line":
            lines.insert(i, lines[i])
        else:
            j = c.integer(0, len(lines) - 1)
            lines[i], lines[j] = lines[j], lines[i]
        return b"".join(lines)
    if kind == "flip_byte" and data:
        i = c.integer(0, len(data) - 1)
        return data[:i] + bytes([data[i] ^ (1 << c.integer(0, 7))]) + data[i + 1:]
    if kind == "insert_byte":
        i = c.integer(0, len(data))
        return data[:i] + bytes([c.integer(0, 255)]) + data[i:]
    if kind == "delete_byte" and data:
        i = c.integer(0, len(data) - 1)
        return data[:i] + data[i + 1:]
    if kind == "replace_number":
        spans = [m.span() for m in _NUMBER.finditer(data)]
        if spans:
            a, b = _pick(c, spans)
            return data[:a] + _pick(c, NUMBER_TOKENS) + data[b:]
    if kind == "scale_number":  # times 10**k (k up to 320) or 10**-k, in the number's own format
        spans = [m.span() for m in _NUMBER.finditer(data)]
        if spans:
            a, b = _pick(c, spans)
            num = data[a:b]
            digits = c.integer(1, 320)
            point = num.find(b".")
            if c.integer(0, 1):
                at = point if point >= 0 else len(_NUMBER_INT.match(num).group(0))
                num = num[:at] + b"0" * digits + num[at:]
            else:
                sign = len(num) - len(num.lstrip(b"+-"))
                num = num[:sign] + b"0." + b"0" * digits + num[sign:].replace(b".", b"", 1)
            return data[:a] + num + data[b:]
    if kind == "truncate":
        return data[:c.integer(0, len(data))]
    if kind == "insert_unicode":
        i = c.integer(0, len(data))
        return data[:i] + c.unicode().encode("utf-8") + data[i:]
    if kind == "change_case":
        how = _pick(c, ("lower", "upper", "swapcase", "title"))
        spans = [m.span() for m in _KEYWORD.finditer(data)]
        if not spans or c.integer(0, 3) == 0:
            return getattr(data, how)()  # the whole file
        a, b = _pick(c, spans)
        return data[:a] + getattr(data[a:b], how)() + data[b:]
    return data


def mutate(lines: list[bytes], c, max_lines: int) -> bytes:
    """A window of at most ``max_lines`` lines of a seed (usually its start), 1..MAX_MUTATIONS
    edits applied."""
    last = max(0, len(lines) - max_lines)
    start = c.integer(0, last) if last and c.integer(0, 1) else 0
    data = b"".join(lines[start:start + max_lines])
    for _ in range(c.integer(1, MAX_MUTATIONS)):
        data = mutate_once(data, c)
    return data


@st.composite
def mutated_seed(draw, reader: str) -> tuple[bytes, str | None]:
    """Fast tier: a mutated seed, every choice drawn (and shrunk) by hypothesis."""
    _, lines, mname = draw(st.sampled_from(SEEDS[reader]))
    return mutate(lines, HypothesisChoices(draw), MAX_SEED_LINES[reader]), mname


def seeded_mutation(reader: str):
    """Slow tier: a mutated seed, the choices made by a Random seeded from hypothesis."""
    cap = MAX_SEED_LINES[reader]
    return st.tuples(st.sampled_from(SEEDS[reader]), st.integers(0, 2**32 - 1)).map(
        lambda t: (mutate(t[0][1], RandomChoices(t[1]), cap), t[0][2]))


def random_bytes(reader: str):
    """Random bytes, read (for a toolpath) with one of the machines."""
    names = MACHINE_NAMES if reader != "machine" else [None]
    return st.tuples(st.binary(max_size=MAX_RANDOM_BYTES), st.sampled_from(names))


def random_text():
    """Random unicode text (machine files only: parse_machine takes text)."""
    return st.tuples(st.text(max_size=MAX_RANDOM_BYTES).map(lambda t: t.encode("utf-8")),
                     st.none())


# -- the property ----------------------------------------------------------------------------

#: tier -> reader -> outcome ("result", "InputError", ...) -> count
COUNTS: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(int)))
#: tier -> reader -> strategy -> count
BY_STRATEGY: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(int)))
TIMES: dict = {}
_YAML_BREAK = re.compile(rb"\r\n|[\r\n]|\xc2\x85|\xe2\x80[\xa8\xa9]")
_INTERNALS = re.compile(r"Traceback|<[A-Za-z_][\w.]* object at 0x|\bFile \"|\bline \d+, in ")

def known_bug(exc: BaseException) -> str | None:  # noqa: ARG001
    """No exception other than FeedoptError is tolerated (the bugs the fuzzer found are fixed)."""
    return None


def check_error(exc: FeedoptError, source: str, data: bytes) -> None:
    """A user-facing error: one non-empty line; an InputError names the file and a real line."""
    msg = str(exc)
    assert msg.strip(), f"empty error message ({type(exc).__name__})"
    assert len(msg.splitlines()) == 1, f"multi-line error message: {msg!r}"
    assert not _INTERNALS.search(msg), f"error message shows internals: {msg!r}"
    if isinstance(exc, InputError):
        assert exc.path == source and msg.startswith(f"{source}:"), \
            f"InputError does not name the file {source}: {msg!r}"
        assert exc.message.strip(), f"InputError without a message: {msg!r}"
        if exc.line is not None:
            nlines = data.count(b"\n") + 1
            if source.endswith(".yaml"):  # YAML also counts CR, NEL, LS and PS as line breaks
                nlines = max(nlines, len(_YAML_BREAK.findall(data)) + 1)
            assert 1 <= exc.line <= nlines, f"line {exc.line} of a {nlines}-line file: {msg!r}"


def check_toolpath(tp: Toolpath, source: str, data: bytes) -> None:
    """What every later stage relies on: finite coordinates, unit tool axes, sane moves/feeds."""
    n = len(tp)
    assert n >= 2 and tp.source == source
    assert tp.P_mm.shape == (n, 3) and tp.O.shape == (n, 3)
    assert np.isfinite(tp.P_mm).all(), "non-finite tooltip coordinates"
    assert np.abs(tp.P_mm).max() <= MAX_COORD_MM, "coordinates out of range"
    assert np.isfinite(tp.O).all(), "non-finite tool axis"
    np.testing.assert_allclose(np.linalg.norm(tp.O, axis=1), 1.0, rtol=0, atol=1e-9)
    assert set(tp.move.tolist()) <= {START, RAPID, FEED}
    f = tp.feed_mm_min
    assert f.shape == (n,) and np.all(np.isnan(f) | (np.isfinite(f) & (f >= 0))), "bad feeds"
    nlines = data.count(b"\n") + 1
    assert tp.line.shape == (n,) and tp.line.min() >= 1 and tp.line.max() <= nlines
    assert all(0 <= st_.index <= n and 1 <= st_.line <= nlines for st_ in tp.statements)
    if tp.axes is not None:
        assert tp.axes.shape == (n, len(tp.axis_names)) and np.isfinite(tp.axes).all()
    assert tp.units in ("mm", "inch")
    assert all(isinstance(w, str) and w for w in tp.warnings)


def check_machine(m: Machine, source: str) -> None:
    assert isinstance(m, Machine) and m.source == source
    assert m.axis_names == KINEMATICS_AXES[m.kinematics.kind]
    for a in m.axes:
        lim = (a.limits.vmax, a.limits.amax, a.limits.jmax)
        assert all(math.isfinite(v) and v > 0 for v in lim), (a.name, lim)
    assert 0 < m.servo_period_s <= 0.1 and math.isfinite(m.contour_position_mm)


def run_reader(reader: str, data: bytes, mname: str | None, workdir: Path, tier: str,
               via_text: bool = False, suffix: str | None = None) -> str:
    """Feed ``data`` to ``reader`` as the CLI would and check the outcome; return it."""
    path = workdir / f"fuzz_{reader}{suffix or SUFFIX[reader]}"
    source = str(path)
    path.write_bytes(data)
    counts = COUNTS[tier][reader]
    try:
        if reader == "machine":
            out = parse_machine(data.decode("utf-8"), source) if via_text else load_machine(path)
        else:
            m = machine(mname)
            out = read_toolpath(path, kinematics=m.kinematics)
            check_compatible(out, m)
    except FeedoptError as exc:
        outcome = type(exc).__name__
        counts[outcome] += 1
        check_error(exc, source, data)
        return outcome
    except Exception as exc:
        what = known_bug(exc)
        if what is None:
            counts["other exception"] += 1
            raise
        counts[f"known bug: {type(exc).__name__}"] += 1
        return "known bug"
    counts["result"] += 1
    if reader == "machine":
        check_machine(out, source)
    else:
        check_toolpath(out, source, data)
    return "result"


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """Where each example is written: in RAM when there is a tmpfs (writing a file there is ~50x
    faster than on a disk-backed /tmp, and the slow tier writes 40,000 of them)."""
    shm = Path("/dev/shm")
    if shm.is_dir() and os.access(shm, os.W_OK):
        d = Path(tempfile.mkdtemp(prefix="feedopt-fuzz-", dir=shm))
        yield d
        shutil.rmtree(d, ignore_errors=True)
    else:
        yield tmp_path_factory.mktemp("fuzz")


def _plain(d):
    return {k: _plain(v) for k, v in d.items()} if isinstance(d, dict) else d


@pytest.fixture(scope="module", autouse=True)
def fuzz_report():
    """Write COUNTS (and the slow tier's times) to $FEEDOPT_FUZZ_REPORT after the module."""
    yield
    dest = os.environ.get("FEEDOPT_FUZZ_REPORT")
    if dest:
        report = {
            "examples": _plain(COUNTS),
            "totals": {tier: {reader: sum(o.values()) for reader, o in by.items()}
                       for tier, by in COUNTS.items()},
            "by_strategy": _plain(BY_STRATEGY),
            "slow_seconds": {reader: t["seconds"] for reader, t in TIMES.items()},
            "settings": {"fast_examples": FAST_EXAMPLES, "slow_examples": SLOW_EXAMPLES,
                         "max_seed_lines": MAX_SEED_LINES, "max_mutations": MAX_MUTATIONS,
                         "max_random_bytes": MAX_RANDOM_BYTES},
            "seeds": {reader: [name for name, _, _ in seeds] for reader, seeds in SEEDS.items()},
        }
        Path(dest).write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")


# -- fast tier -------------------------------------------------------------------------------

FAST = settings(max_examples=FAST_EXAMPLES, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.mark.parametrize("reader", READERS)
@FAST
@given(drawn=st.data())
def test_random_bytes(workdir, reader, drawn):
    data, mname = drawn.draw(random_bytes(reader))
    run_reader(reader, data, mname, workdir, "fast")


@pytest.mark.parametrize("reader", READERS)
@FAST
@given(drawn=st.data())
def test_mutated_seeds(workdir, reader, drawn):
    data, mname = drawn.draw(mutated_seed(reader))
    run_reader(reader, data, mname, workdir, "fast")


@pytest.mark.parametrize("reader", ["csv", "apt", "gcode"])
@FAST
@given(drawn=st.data())
def test_mutated_seeds_format_sniffed(workdir, reader, drawn):
    """A ``.txt`` file goes through the content sniffer (detect_format) before a reader."""
    data, mname = drawn.draw(mutated_seed(reader))
    run_reader(reader, data, mname, workdir, "fast", suffix=".txt")


@FAST
@given(drawn=st.data())
def test_parse_machine_text(workdir, drawn):
    """parse_machine on random text and on mutated machine files that are still UTF-8."""
    data, _ = drawn.draw(st.one_of(random_text(), mutated_seed("machine")))
    try:
        data.decode("utf-8")
    except UnicodeDecodeError:
        return
    run_reader("machine", data, None, workdir, "fast", via_text=True)


def test_seeds_are_read_as_they_are(workdir):
    """Unmutated seeds give results (so mutations start from valid input)."""
    for reader, seeds in SEEDS.items():
        assert seeds, f"no seed for {reader}"
        for name, lines, mname in seeds:
            assert run_reader(reader, b"".join(lines), mname, workdir, "seeds") == "result", name


# -- slow tier -------------------------------------------------------------------------------

@functools.lru_cache(maxsize=None)
def any_input(reader: str):
    """The slow tier's inputs: (strategy, (bytes, machine name)): random bytes and seeded
    mutations of the seeds; for the machine loader also random text and mutations through
    parse_machine."""
    options = [st.tuples(st.just("bytes"), random_bytes(reader)),
               st.tuples(st.just("mutation"), seeded_mutation(reader))]
    if reader == "machine":
        options += [st.tuples(st.just("text"), random_text()),
                    st.tuples(st.just("text mutation"), seeded_mutation(reader))]
    return st.one_of(options)


@pytest.mark.slow
@pytest.mark.parametrize("reader", READERS)
@settings(max_examples=SLOW_EXAMPLES, derandomize=True, database=None, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(drawn=st.data())
def test_slow_fuzz(workdir, reader, drawn):
    now = time.perf_counter()
    t = TIMES.setdefault(reader, {"first": now})
    t["seconds"] = round(now - t["first"], 1)
    strategy, (data, mname) = drawn.draw(any_input(reader))
    via_text = False
    if strategy.startswith("text"):
        try:
            data.decode("utf-8")
            via_text = True
        except UnicodeDecodeError:
            pass
    BY_STRATEGY[f"slow:{reader}"][reader][strategy + (" (parse_machine)" if via_text else "")] += 1
    run_reader(reader, data, mname, workdir, f"slow:{reader}", via_text=via_text)


@pytest.mark.slow
@pytest.mark.parametrize("reader", READERS)
def test_slow_fuzz_counts(reader):
    """After test_slow_fuzz[reader]: it ran SLOW_EXAMPLES examples and none raised anything but
    a FeedoptError (or a known, reported bug)."""
    counts = COUNTS[f"slow:{reader}"][reader]
    total = sum(counts.values())
    print(f"fuzz {reader}: {total} examples: {dict(counts)}")
    if total == 0:
        pytest.skip("test_slow_fuzz did not run in this session")
    assert counts.get("other exception", 0) == 0
    assert total >= SLOW_EXAMPLES, dict(counts)


# -- regression tests for the bugs the fuzzer found ------------------------------------------
# Each was a Python exception (a traceback from the CLI) or a silently wrong result before.

def _machine_text(name: str, old: str, new: str) -> str:
    text = (CONFIGS / f"{name}.yaml").read_text()
    assert old in text
    return text.replace(old, new, 1)


@pytest.mark.parametrize("name, text, line, message", [
    # inch -> mm overflowed to inf; csv and apt then dropped the point as a "duplicate"
    ("inch.ngc", "G20 G90 G94\nG0 X0 Y0 Z0\nG1 X" + "9" * 308 + " F10\n", 3, "out of range"),
    ("inch.csv", "x_in,y_in,z_in\n0,0,0\n1e308,0,0\n5,0,0\n", 3, "out of range"),
    ("inch.apt", "UNITS/INCHES\nGOTO/0,0,0\nGOTO/1e308,0,0\nGOTO/1,0,0\n", 3, "out of range"),
    ("huge.ngc", "G21 G90 G94\nG0 X0 Y0 Z0\nG1 X1" + "0" * 20 + " F10\n", 3, "out of range"),
    # feed unit conversion and inverse-time feeds (length * F) overflowed to an infinite feed
    ("feed.csv", "x,y,z,feed_in_min\n0,0,0,1\n1,0,0,1e308\n", 3, "feed inf mm/min"),
    ("g93.ngc", "G21 G90 G93\nG0 X0 Y0 Z0\nG1 X10 F" + "9" * 308 + "\n", 3, "feed inf mm/min"),
])
def test_overflowing_numbers_are_input_errors(tmp_path, name, text, line, message):
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(InputError) as exc:
        read_toolpath(p, kinematics=machine("thesis-5axis-ac").kinematics)
    assert str(exc.value).startswith(f"{p}:{line}: ") and message in str(exc.value)
    check_error(exc.value, str(p), p.read_bytes())


def test_machine_file_with_control_characters(tmp_path):
    # PyYAML refuses them in the loader's constructor, which stood outside the try
    text = _machine_text("thesis-2axis", "name: thesis-2axis", "name: thesis\x00-2axis")
    with pytest.raises(InputError, match=r"^m\.yaml:5: character U\+0000 is not allowed"):
        parse_machine(text, "m.yaml")
    p = tmp_path / "m.yaml"
    p.write_bytes(b"name: x\n\x1b[31m\n")
    with pytest.raises(InputError) as exc:
        load_machine(p)
    assert str(exc.value).startswith(f"{p}:2: character U+001B")
    check_error(exc.value, str(p), p.read_bytes())


def test_machine_file_not_utf8_names_the_line(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_bytes(b"name: x\nkinematics: xy\ndescription: Fr\xe4se\n")
    with pytest.raises(InputError, match=r":3: byte 0xe4 is not UTF-8 text"):
        load_machine(p)


@pytest.mark.parametrize("old, new, line, message", [
    # PyYAML's constructors raised ValueError / AttributeError for these
    ("vmax: 250,", "vmax: 2001-02-30,", 13, "cannot read '2001-02-30' as timestamp"),
    ("vmax: 250,", "vmax: !!int x,", 13, "cannot read 'x' as int"),
    ("vmax: 250,", "vmax: !!float x,", 13, "cannot read 'x' as float"),
    ("vmax: 250,", "vmax: !!timestamp x,", 13, "cannot read 'x' as timestamp"),
    ("vmax: 250,", "vmax: " + "9" * 5000 + ",", 13, "cannot read '999"),  # > 4300 digits
    # an int beyond the float range: OverflowError in float()
    ("vmax: 250,", "vmax: " + "9" * 400 + ",", 13,
     "axes.X.limits.vmax: must be finite, got an integer too large for a float"),
    ("vmax: 250,", "vmax: -0x" + "f" * 5000 + ",", 13, "integer too large for a float"),
    # unhashable keys and kinematics types: TypeError
    ("name: thesis-2axis", "[name]: thesis-2axis", 5, "a key must be a plain value"),
    ("  X:", "  {X: 1}:", 10, "a key must be a plain value"),
    ("kinematics: xy", "kinematics: {type: [xy]}", 7, "kinematics.type ['xy'] is not one of"),
    ("kinematics: xy", "kinematics: {type: {xy: 1}}", 7, "kinematics.type {'xy': 1} is not one"),
])
def test_machine_file_value_errors(old, new, line, message):
    text = _machine_text("thesis-2axis", old, new)
    with pytest.raises(InputError) as exc:
        parse_machine(text, "m.yaml")
    assert str(exc.value).startswith(f"m.yaml:{line}: ") and message in str(exc.value)
    check_error(exc.value, "m.yaml", text.encode())


def test_travel_beyond_float_range():
    text = _machine_text("linuxcnc-xyzbc-trt", "travel_mm: [-200, 200]",
                         "travel_mm: [-" + "9" * 400 + ", 200]")
    with pytest.raises(InputError, match=r"m\.yaml:\d+: axes\.X\.travel_mm"):
        parse_machine(text, "m.yaml")


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_servo_polynomial_overflow():
    text = _machine_text("thesis-2axis", "J: 7.00e-3", "J: 1.0e-320")
    with pytest.raises(InputError, match=r"m\.yaml:\d+: axes\.X"):
        parse_machine(text, "m.yaml")


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("loop", ["{num: [" + "9" * 400 + "], den: [1, 1]}",
                                  "{num: [1], den: [1.0e-320, 1, 1]}"])
def test_closed_loop_out_of_range(loop):
    text = _machine_text("thesis-2axis", "plant: {Ka: 6.57, Kt: 0.48, rg: 1.59, J: 7.00e-3, B: 2.36e-2}",
                         "closed_loop: " + loop).replace("    pid: {Kp: 25, Ki: 50, Kd: 0.3}\n", "", 1)
    with pytest.raises(InputError, match=r"m\.yaml:\d+: axes\.X"):
        parse_machine(text, "m.yaml")


@pytest.mark.parametrize("header, row, message", [
    ("x_\u2028mm,y,z", "abc,0,0", "column 'x_\\u2028mm': 'abc' is not a number"),
    ("x_\x0bmm,y,z", "abc,0,0", "column 'x_\\x0bmm': 'abc' is not a number"),
    ("x,y,z,feed_\x1cmm/min", "1,0,0,-1", "column 'feed_\\x1cmm/min': feed -1 must be positive"),
])
def test_csv_column_names_with_line_breaks_are_quoted(tmp_path, header, row, message):
    # str.splitlines() breaks at VT, FS, NEL, LS, PS...: the one-line message had several lines
    p = tmp_path / "t.csv"
    p.write_text(f"{header}\n0,0,0{',1' if 'feed' in header else ''}\n{row}\n")
    with pytest.raises(InputError) as exc:
        read_toolpath(p)
    assert str(exc.value) == f"{p}:3: {message}"
    check_error(exc.value, str(p), p.read_bytes())


def test_machine_unknown_key_with_line_break_is_quoted():
    text = _machine_text("thesis-2axis", "Kd: 0.3}", "Kd:#\u20290.3}")
    with pytest.raises(InputError) as exc:
        parse_machine(text, "m.yaml")
    assert "unknown key axes.X.pid.'Kd:#\\u20290.3'" in str(exc.value)
    check_error(exc.value, "m.yaml", text.encode())


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("block, message", [
    ("G2 X1 Y0 R" + "9" * 200, "arc radius is too large"),  # the centre overflows: r * r is inf
    ("G2 X0 Y0 I" + "9" * 308 + " J" + "9" * 308, "arc would need infinitely many segments"),
    ("G2 X0 Y0 I1 P" + "9" * 308, "arc would need infinitely many segments"),
])
def test_gcode_arc_with_a_huge_radius_or_turn_count(tmp_path, block, message):
    # the chord step was 0 and linearise_arc divided by it (ZeroDivisionError), or the segment
    # count was inf (OverflowError in math.ceil)
    p = tmp_path / "t.ngc"
    p.write_text(f"G21 G90 G94\nG0 X0 Y0 Z0\n{block} F100\n")
    with pytest.raises(InputError, match=f":3: {message}"):
        read_toolpath(p, kinematics=machine("thesis-5axis-ac").kinematics)


@pytest.mark.parametrize("value", ["1e999", "nan", "-inf"])
def test_apt_cycle_clearance_must_be_finite(tmp_path, value):
    # float() took it, and the point after CYCLE/OFF became NaN (or was dropped as a duplicate)
    p = tmp_path / "t.apt"
    p.write_text(f"GOTO/0,0,0\nCYCLE/DRILL,RTRCTO,{value}\nGOTO/1,1,1\nCYCLE/OFF\nGOTO/2,2,2\n")
    with pytest.raises(InputError, match=rf":2: CYCLE RTRCTO is {value}: the clearance must be"):
        read_toolpath(p)


def test_apt_circle_with_a_huge_radius(tmp_path):
    # 1 - chord_tol / r rounded to 1: the chord step was 0 and arc_points divided by it
    p = tmp_path / "t.apt"
    p.write_text("GOTO/1e14,0,0\nCIRCLE/0,0,0,0,0,1,1e14\nGOTO/-1e14,0,0\n")
    with pytest.raises(InputError, match=r":3: CIRCLE at line 2: radius 1e\+14 mm at chord "
                       "tolerance 0.001 mm needs infinitely many chords"):
        read_toolpath(p)


def test_gcode_g_word_near_the_float_maximum(tmp_path):
    # round(v * 10) of an inf raised OverflowError
    p = tmp_path / "t.ngc"
    p.write_text("G21 G90 G94\nG0 X0 Y0 Z0\nG" + "9" * 308 + " X1\n")
    with pytest.raises(InputError, match=r":3: unknown G code G999"):
        read_toolpath(p)
