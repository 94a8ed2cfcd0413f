r"""LinuxCNC configurations -> feedopt machine files: an INI reader that follows LinuxCNC's own
rules, and the conversion of its kinematics, limits, units and servo period (placeholders for the rest).

The INI rules are those of LinuxCNC's ``IniFile::Find`` (src/libnml/inifile/inifile.cc):

* a comment line starts (after blanks) with ``#`` or ``;``; inside a value they are text, not a
  comment (a number is read as C's ``sscanf("%lf")`` reads it: its leading number);
* only the first ``[SECTION]`` of a name is searched, and in it the first ``KEY`` (repeated keys
  such as ``HALCMD`` are read in order); section and key names are case-sensitive;
* a line ending in a backslash continues on the next; ``#INCLUDE file`` (the ``linuxcnc``
  start script's one-level include) inserts a file;
* ``[SECTION]KEY`` inside a HAL command is the INI value (halcmd substitutes it).

Kinematics parameters live in HAL, not in the INI: what the INI's own ``HALCMD`` lines set
(``setp``, or ``sets`` on a signal ``net``-ed to the pin) is read; HAL files are not.
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import FeedoptError, InputError

#: the placeholder value of machine.PLACEHOLDER (io/ may not import machine.py)
PLACEHOLDER = "FILL_ME"


@dataclass(frozen=True)
class IniValue:
    """One ``KEY = VALUE`` of an INI file, with where it stands."""

    value: str
    file: str
    line: int

    @property
    def where(self) -> str:
        return f"{self.file}:{self.line}"


@dataclass(frozen=True)
class Ini:
    """A LinuxCNC INI file: for each section name the entries of its first occurrence, every
    occurrence of each key in file order."""

    source: str
    sections: dict
    section_lines: dict
    warnings: tuple[str, ...] = ()

    def all(self, section: str, key: str) -> list[IniValue]:
        return list(self.sections.get(section, {}).get(key, ()))

    def get(self, section: str, key: str) -> IniValue | None:
        """The value LinuxCNC reads: the first occurrence in the first such section; None
        when absent or empty (LinuxCNC's Find returns nothing for ``KEY =``)."""
        vals = self.all(section, key)
        if not vals or vals[0].value == "":
            return None
        return vals[0]


def read_ini(path: str | Path) -> Ini:
    """Read a LinuxCNC INI file (see the module docstring for the rules)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise InputError(str(p), None, "INI file not found") from None
    except OSError as exc:
        raise InputError(str(p), None, f"cannot read: {exc.strerror or exc}") from None
    if b"\0" in data:
        raise InputError(str(p), data[:data.index(b"\0")].count(b"\n") + 1,
                         "a NUL byte: this is not a text file (is it a LinuxCNC INI file?)")
    try:
        text, note = data.decode("utf-8"), None
    except UnicodeDecodeError as exc:
        # LinuxCNC reads bytes; older configurations have Latin-1 comments (the values feedopt
        # reads are ASCII either way)
        line = data[:exc.start].count(b"\n") + 1
        text, note = data.decode("latin-1"), f"{p}:{line}: not UTF-8 text; read as Latin-1"
    ini = parse_ini(text, str(p), p.parent)
    if note:
        ini = Ini(ini.source, ini.sections, ini.section_lines, (note,) + ini.warnings)
    return ini


_INCLUDE = re.compile(r"^\s*#INCLUDE\s+(\S.*?)\s*$")


def _physical_lines(text: str, source: str, base: Path | None, warnings: list, depth: int = 0):
    """(file, line, text) of every line, #INCLUDE files expanded one level deep."""
    if re.search(r"\r(?!\n)", text):
        k = text.count("\n", 0, re.search(r"\r(?!\n)", text).start()) + 1
        raise InputError(source, k, "a carriage return that does not end a line (LinuxCNC refuses "
                         "such a file: 'ambiguous carriage returns')")
    for k, line in enumerate(text.replace("\r\n", "\n").split("\n"), start=1):
        m = _INCLUDE.match(line)
        if m and base is not None:
            if depth:
                warnings.append(f"{source}:{k}: #INCLUDE inside an included file is not expanded "
                                "(LinuxCNC expands one level only)")
                continue
            name = os.path.expanduser(m.group(1))
            inc = Path(name) if os.path.isabs(name) else base / name
            if not inc.is_file() and Path(name).is_file():
                inc = Path(name)          # relative to the working directory, as LinuxCNC allows
            try:
                sub = inc.read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError) as exc:
                raise InputError(source, k, f"#INCLUDE {m.group(1)}: cannot read {inc} "
                                 f"({getattr(exc, 'strerror', None) or exc})") from None
            yield from _physical_lines(sub, str(inc), inc.parent, warnings, depth + 1)
            continue
        yield source, k, line


def parse_ini(text: str, source: str = "<ini>", base: Path | None = None) -> Ini:
    """Parse INI text; ``base`` is the directory #INCLUDE names are relative to."""
    warnings: list[str] = []
    sections: dict = {}
    section_lines: dict = {}
    current = None           # the entries dict being filled, None outside (or in a repeat)
    pending = None           # (file, line, text so far) of a line continued with a backslash
    for file, k, raw in _physical_lines(text, source, base, warnings):
        if pending is not None:
            file, k, raw = pending[0], pending[1], pending[2] + raw
            pending = None
        stripped = raw.strip()
        if not stripped or stripped[0] in "#;":
            continue
        if stripped[0] == "[":
            end = stripped.find("]")
            if end < 0:
                raise InputError(file, k, f"section header {stripped!r} has no closing ']'")
            name = stripped[1:end].strip()
            if name in sections:
                warnings.append(f"{file}:{k}: [{name}] again (first at line {section_lines[name][1]}): "
                                "LinuxCNC reads only the first, and so does feedopt")
                current = None
            else:
                current = sections[name] = {}
                section_lines[name] = (file, k)
            continue
        if raw.endswith("\\"):
            # LinuxCNC joins the next line without the backslash (and allows nothing after it)
            pending = (file, k, raw[:-1])
            continue
        if current is None:
            continue          # before any section, or in an ignored repeat of one
        key, eq, value = stripped.partition("=")
        key = key.strip()
        if not eq or not key or any(c.isspace() for c in key):
            warnings.append(f"{file}:{k}: {stripped[:40]!r} is not a KEY = VALUE line; ignored")
            continue
        current.setdefault(key, []).append(IniValue(value.strip(), file, k))
    if pending is not None:
        warnings.append(f"{pending[0]}:{pending[1]}: the last line ends in a backslash")
    return Ini(source, sections, section_lines, tuple(warnings))


_LEADING_FLOAT = re.compile(r"\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)")


def ini_number(ini: Ini, section: str, key: str, warnings: list, required: bool = False) -> float | None:
    """A number as LinuxCNC reads it (its leading number; trailing text is warned about);
    None when absent (an error when ``required``)."""
    v = ini.get(section, key)
    vals = ini.all(section, key)
    if len(vals) > 1:
        warnings.append(f"{vals[1].where}: [{section}] {key} again (first at line {vals[0].line}): "
                        "LinuxCNC uses the first")
    if v is None:
        if required:
            raise InputError(ini.source, ini.section_lines.get(section, (None, None))[1],
                             f"[{section}] {key} is missing")
        return None
    m = _LEADING_FLOAT.match(v.value)
    if not m:
        raise InputError(v.file, v.line, f"[{section}] {key} = {v.value!r} is not a number")
    x = float(m.group(1))
    if not math.isfinite(x):
        raise InputError(v.file, v.line, f"[{section}] {key} = {v.value!r} is not a finite number")
    rest = v.value[m.end():].strip()
    if rest:
        warnings.append(f"{v.where}: [{section}] {key} = {v.value!r}: LinuxCNC reads the number "
                        f"{m.group(1)} and ignores {rest!r} (# and ; after a value are not comments "
                        "in a LinuxCNC INI); so does feedopt")
    return x


# -- units -------------------------------------------------------------------------------------

#: LinuxCNC's [TRAJ] unit names, as units per mm and units per degree (emc/ini/initraj.cc)
_LINEAR_UNITS = {"mm": 1.0, "metric": 1.0, "in": 1 / 25.4, "inch": 1 / 25.4, "imperial": 1 / 25.4}
_ANGULAR_UNITS = {"deg": 1.0, "degree": 1.0, "grad": 0.9, "gon": 0.9, "rad": math.pi / 180,
                  "radian": math.pi / 180}


def _units(ini: Ini, key: str, table: dict, what: str) -> tuple[float, str]:
    """(units per mm or per degree, how the INI says it) of [TRAJ] LINEAR_UNITS/ANGULAR_UNITS."""
    v = ini.get("TRAJ", key)
    if v is None:
        raise InputError(ini.source, ini.section_lines.get("TRAJ", (None, None))[1],
                         f"[TRAJ] {key} is missing: feedopt needs to know the {what} unit "
                         f"({' or '.join(sorted(set(table)))})")
    name = v.value.lower()
    if name in table:
        return table[name], v.value
    m = _LEADING_FLOAT.match(v.value)
    if m and float(m.group(1)) > 0 and math.isfinite(float(m.group(1))):
        return float(m.group(1)), v.value          # a number: units per mm (per degree)
    raise InputError(v.file, v.line, f"[TRAJ] {key} = {v.value!r}: expected one of "
                     f"{', '.join(table)} or a positive number of units per {'mm' if what == 'linear' else 'degree'}")


# -- kinematics modules ------------------------------------------------------------------------

@dataclass(frozen=True)
class KinsModule:
    """What feedopt knows of one LinuxCNC kinematics module."""

    kind: str                       #: feedopt kinematics.type
    coordinates: str                #: the module's default joint letters
    #: (machine-file key, index, HAL pin name, LinuxCNC's default in machine units)
    params: tuple = ()
    note: str = ""


_TRT = (("rot_point_mm", 0, "x-rot-point", 0.0), ("rot_point_mm", 1, "y-rot-point", 0.0),
        ("rot_point_mm", 2, "z-rot-point", 0.0), ("axis_offset_mm", 0, "x-offset", 0.0),
        ("axis_offset_mm", 1, "y-offset", 0.0), ("axis_offset_mm", 2, "z-offset", 0.0),
        ("tool_length_mm", None, "tool-offset", 0.0))
KINS_MODULES = {
    # (the thesis's ac-table reads C the other way round and 180 deg off: a chain with both
    # senses as LinuxCNC's module has them, docs/kinematics.md)
    "xyzac-trt-kins": KinsModule("chain", "XYZAC", _TRT,
                                 "A tilts the table about X, C turns on it (LinuxCNC's xyzac-trt-kins)"),
    "xyzbc-trt-kins": KinsModule("bc-table", "XYZBC", _TRT,
                                 "B tilts the table about Y, C turns on it (LinuxCNC's xyzbc-trt-kins)"),
    "xyzab-tdr-kins": KinsModule("ab-table", "XYZAB", _TRT[:6] + (("tool_length_mm", None, "tool-offset-z", 0.0),),
                                 "A and B, a dual rotary table (LinuxCNC's xyzab_tdr_kins)"),
    # (5axiskins turns the tool by 180 deg - B: a bc-head chain with B reversed)
    "5axiskins": KinsModule("chain", "XYZBCW", (("tool_length_mm", None, "pivot-length", 250.0),),
                            "a head-head bridge mill: C then B in the head (LinuxCNC's 5axiskins); "
                            "tool_length_mm is the pivot length, spindle nose to the B axis"),
    "maxkins": KinsModule("b-head-c-table", "XYZABCUVW", (("tool_length_mm", None, "pivot-length", 0.666),),
                          "a B tilting head over a C rotary table (LinuxCNC's maxkins); tool_length_mm "
                          "is the pivot length"),
}
_TRIVIAL = ("trivkins", "gentrivkins")


def _module_key(name: str) -> str:
    return name.strip().lower().replace("_", "-")


def _kinematics(ini: Ini) -> tuple[str, str, KinsModule | None, dict, IniValue]:
    """(module as written, joint letters, module info (None for trivkins), its parameters, the line)."""
    v = ini.get("KINS", "KINEMATICS")
    if v is None:
        raise InputError(ini.source, ini.section_lines.get("KINS", (None, None))[1],
                         "[KINS] KINEMATICS is missing: feedopt needs the kinematics module")
    words = v.value.split()
    module, args = words[0], dict(w.split("=", 1) for w in words[1:] if "=" in w)
    key = _module_key(module)
    coords = args.get("coordinates")
    traj = ini.get("TRAJ", "COORDINATES")
    if key in _TRIVIAL:
        letters = (coords or (traj.value if traj else "XYZ")).replace(" ", "").upper()
        axes = "".join(dict.fromkeys(letters))
        if set(axes) - set("XYZ"):
            raise InputError(v.file, v.line, f"[KINS] KINEMATICS = {v.value}: {module} maps joints to axes "
                             f"one to one, so LinuxCNC does no tool-centre-point transform for the rotary "
                             f"axes of {axes}; feedopt needs the rotaries' geometry: use the machine's "
                             "trt/tdr kinematics module, or write the machine file by hand")
        return module, letters, None, args, v
    if key not in KINS_MODULES:
        raise InputError(v.file, v.line, f"[KINS] KINEMATICS = {v.value}: feedopt cannot determine the "
                         f"machine's geometry from the module {module} (it reads "
                         f"{', '.join(sorted(KINS_MODULES))} and trivkins for XYZ machines); "
                         "write the machine file by hand (docs/linuxcnc.md)")
    info = KINS_MODULES[key]
    letters = (coords or info.coordinates).replace(" ", "").upper()
    if key == "maxkins":
        letters = info.coordinates         # maxkins's joints are X..W in order, always
    return module, letters, info, args, v


def _hal_commands(ini: Ini, warnings: list) -> list[tuple[list[str], IniValue]]:
    """The INI's [HAL] HALCMD lines, split into words, with [SECTION]KEY substituted."""
    out = []
    for v in ini.all("HAL", "HALCMD"):
        def sub(m, v=v):
            ref = ini.get(m.group(1), m.group(2))
            if ref is None:
                warnings.append(f"{v.where}: [{m.group(1)}]{m.group(2)} is not in the INI")
                return m.group(0)
            return ref.value
        text = re.sub(r"\[([A-Za-z0-9_]+)\]([A-Za-z0-9_]+)", sub, v.value)
        out.append((text.split(), v))
    return out


def _hal_params(ini: Ini, component: str, info: KinsModule, warnings: list):
    """For each parameter pin of the module: (value in machine units or None, source text,
    driven at run time by another pin)."""
    cmds = _hal_commands(ini, warnings)
    setp, sets, member = {}, {}, {}
    for words, v in cmds:
        if len(words) >= 3 and words[0] == "setp":
            setp[_module_key(words[1])] = (words[2], v)
        elif len(words) >= 3 and words[0] == "sets":
            sets[words[1]] = (words[2], v)
        elif len(words) >= 3 and words[0] == "net":
            sig = words[1]
            for pin in words[2:]:
                if pin in ("=>", "<=", "<=>"):
                    continue
                member.setdefault(sig, []).append(pin)
                member.setdefault(("pin", _module_key(pin)), []).append(sig)
    comp = _module_key(component)
    out = {}
    for key, idx, pin, default in info.params:
        name = f"{comp}.{pin}"
        found = None
        if name in setp:
            text, v = setp[name]
            found = (text, f"setp {pin} {text} ({v.where})", None)
        for sig in member.get(("pin", name), ()):
            others = [p for p in member.get(sig, ()) if not _module_key(p).startswith(comp + ".")
                      and "-gui." not in p and not p.startswith("pyvcp.")]
            if sig in sets:
                text, v = sets[sig]
                found = (text, f"sets {sig} {text}, net to {pin} ({v.where})", None)
            elif others:
                found = (None, f"net {sig}: driven by {', '.join(others)} at run time", others[0])
        if found is None:
            out[(key, idx)] = (default, f"{pin} not set in the INI: LinuxCNC's default {default:g}", None)
            continue
        text, why, driver = found
        if text is None:
            out[(key, idx)] = (default, why, driver)
            continue
        m = _LEADING_FLOAT.fullmatch(text)
        if not m:
            warnings.append(f"{why}: {text!r} is not a number; LinuxCNC's default {default:g} is written")
            out[(key, idx)] = (default, why, None)
        else:
            out[(key, idx)] = (float(text), why, None)
    return out


# -- the machine file --------------------------------------------------------------------------

@dataclass(frozen=True)
class MachineDraft:
    """A machine file made from a LinuxCNC configuration: its text, the keys still holding
    placeholders, and what the user should know."""

    text: str
    kind: str
    placeholders: tuple[str, ...]
    warnings: tuple[str, ...] = field(default=())


def _num(x: float) -> str:
    """A float written exactly (shortest round trip), integers without a fraction."""
    x = float(x)
    return str(int(x)) if x.is_integer() and abs(x) < 1e15 else repr(x)


def _positive(value, option: str) -> float | None:
    if value is None:
        return None
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise FeedoptError(f"{option}: must be a positive finite number, got {value!r}")
    return float(value)


_SERVO_KEYS = ("plant", "pid", "closed_loop", "tracking")


def _servo_models(path: str | None) -> dict:
    """Per axis name, the servo keys of a machine file (e.g. one written by feedopt identify)."""
    if path is None:
        return {}
    import yaml

    try:
        doc = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise FeedoptError(f"--servo-from {path}: cannot read it as a machine file ({exc})") from None
    axes = doc.get("axes") if isinstance(doc, dict) else None
    if not isinstance(axes, dict):
        raise FeedoptError(f"--servo-from {path}: has no axes mapping (expected a feedopt machine file)")
    out = {}
    for name, node in axes.items():
        if isinstance(node, dict):
            keys = {k: node[k] for k in _SERVO_KEYS if k in node}
            if keys:
                out[str(name)] = keys
    if not out:
        raise FeedoptError(f"--servo-from {path}: no axis has a servo model ({', '.join(_SERVO_KEYS)})")
    return out


def _flow(value) -> str:
    """``value`` as one line of YAML (flow style; a string JSON-quoted, which YAML reads)."""
    import json

    import yaml

    if isinstance(value, str):
        return json.dumps(value)
    return yaml.safe_dump(value, default_flow_style=True, width=10_000, sort_keys=False).strip()


@dataclass
class _Context:
    """What the parts of one conversion share: the INI, its unit factors, the options, and
    the warnings and placeholders collected on the way."""

    ini: Ini
    src: str
    mm: float                      #: mm per INI length unit
    deg: float                     #: degrees per INI angle unit
    jerk_s: float | None
    warnings: list
    placeholders: list = field(default_factory=list)

    def placeholder(self, key: str) -> str:
        self.placeholders.append(key)
        return PLACEHOLDER

    def number(self, section: str, key: str) -> float | None:
        return ini_number(self.ini, section, key, self.warnings)

    def jerk(self, amax: str, key: str) -> tuple[str, str]:
        """jmax from --jerk-from-accel (a placeholder without it) and why."""
        if self.jerk_s is not None and amax != PLACEHOLDER:
            return _num(float(amax) / self.jerk_s), f"jmax = amax / {_num(self.jerk_s)} s (--jerk-from-accel)"
        return self.placeholder(key), "jmax: LinuxCNC holds none"


def _chain_lines(cx: _Context, module: str, groups: dict) -> list[str]:
    """``type: chain`` rotaries of the modules no preset reads in LinuxCNC's own senses."""
    vec = {key: [0.0, 0.0, 0.0] for key in ("rot_point_mm", "axis_offset_mm")}
    tool, why_tool = 0.0, "tool-offset"
    for key, items in groups.items():
        for idx, value, why, driver in items:
            if key == "tool_length_mm":
                tool, why_tool = value, why
                if driver:
                    cx.warnings.append(f"{cx.src}: the {module} tool length comes from {driver} at run time "
                                       "(the tool table); the machine file has tool_length_mm 0: set it to "
                                       "the program's tool if the CL data are tool tips")
            else:
                vec[key][idx] = value
    rp, off = vec["rot_point_mm"], vec["axis_offset_mm"]

    def v(x):
        return "[" + ", ".join(_num(c) for c in x) + "]"

    if _module_key(module) == "xyzac-trt-kins":
        rows = [f"    - {{name: A, side: table, direction: [1, 0, 0], point_mm: {v([rp[0], rp[1] + off[1], rp[2] + off[2]])}}}"
                "   # rot-point + (0, y-offset, z-offset)",
                f"    - {{name: C, side: table, direction: [0, 0, 1], point_mm: {v(rp)}}}   # rot-point"]
    else:  # 5axiskins: C then B in the head, the tool at 180 deg - B
        rows = ["    - {name: C, side: head, direction: [0, 0, 1], point_mm: [0, 0, 0]}",
                "    - {name: B, side: head, direction: [0, 1, 0], point_mm: [0, 0, 0], sign: -1}"
                "   # 5axiskins turns the tool by 180 deg - B"]
    return [f"  tool_length_mm: {_num(tool)}   # mm; {why_tool}", "  rotaries:"] + rows


#: the machine axes of each kinematics type
_TYPE_AXES = {"chain": None, "ac-table": "XYZAC", "bc-table": "XYZBC", "ab-table": "XYZAB", "bc-head": "XYZBC",
              "b-head-c-table": "XYZBC", "xyz": "XYZ", "xy": "XY"}


def _header(cx: _Context, lin_text: str, ang_text: str | None, stem: str) -> list[str]:
    machine = cx.ini.get("EMC", "MACHINE")
    return [f"# Machine file made by feedopt machine from-linuxcnc from {cx.src}",
            f"# ({machine.value if machine else 'no [EMC] MACHINE'}).",
            "# Read from the INI: kinematics module, limits and travel per axis ([AXIS_*] and [JOINT_*]:",
            "# the tighter where both give one), tooltip limits ([TRAJ]), servo period ([EMCMOT]),",
            f"# units ([TRAJ] LINEAR_UNITS = {lin_text}" + (f", ANGULAR_UNITS = {ang_text}" if ang_text else "")
            + "; written in mm and rad, travel in degrees).",
            "# A LinuxCNC configuration holds no servo loop model (plant and gains of the loop that",
            "# follows the commands), no jerk limits (unless MAX_JERK) and no contour tolerances: those",
            f"# keys read {PLACEHOLDER} until filled in (feedopt validate names each), or come from the",
            "# options --servo-from, --jerk-from-accel, --contour-um, --contour-mrad.",
            f"name: {_flow(stem)}"]


def _kinematics_lines(cx: _Context, kind: str, module: str, letters: str, info: KinsModule | None,
                      args: dict, kins_line: IniValue) -> list[str]:
    L = ["kinematics:",
         f"  type: {kind}" + (f"          # {info.note}" if info else f"          # {module}: joints {letters}"),
         f"  # from [KINS] KINEMATICS = {kins_line.value} ({kins_line.where})"]
    if info is None:
        return L
    groups: dict = {}
    for (key, idx), (value, why, driver) in _hal_params(cx.ini, module, info, cx.warnings).items():
        groups.setdefault(key, []).append((idx, value * cx.mm, why, driver))
    if kind == "chain":
        return L + _chain_lines(cx, module, groups)
    for key, items in groups.items():
        if key == "tool_length_mm":
            _, value, comment, driver = items[0]
            if driver:
                cx.warnings.append(f"{cx.src}: the {module} tool length comes from {driver} at run time (the "
                                   "tool table); the machine file has tool_length_mm 0: set it to the "
                                   "program's tool if the CL data are tool tips")
            line = f"tool_length_mm: {_num(value)}"
        else:
            vec = [0.0, 0.0, 0.0]
            for idx, value, _, _ in items:
                vec[idx] = value
            line = f"{key}: [{', '.join(_num(v) for v in vec)}]"
            comment = "; ".join(why for _, _, why, _ in items)
        # zero is every preset's default: written as a comment, so that the file also loads
        # where the key is not known yet
        zero = line.endswith(": 0") or line.endswith("[0, 0, 0]")
        L.append(f"  {'# ' if zero else ''}{line}   # mm; {comment}")
    if args.get("sparm"):
        L.append(f"  # {module} sparm={args['sparm']}: feedopt uses the {kind} kinematics throughout")
    L.append("  # LinuxCNC's trt/tdr modules turn the rotaries opposite to the ISO sense unless their")
    L.append("  # conventional-directions pin is set: check the sense of a test move before cutting")
    return L


def _servo_lines(cx: _Context, name: str, present: list[str], servo: dict, servo_from: str | None) -> list[str]:
    if name in servo:
        return [f"    {k}: {_flow(v)}" for k, v in servo[name].items()] + [f"    # servo model from {servo_from}"]
    if servo:
        cx.warnings.append(f"--servo-from {servo_from}: no servo model for axis {name}: placeholders written")
    L = [f"    plant: {cx.placeholder(f'axes.{name}.plant')}   # {{Ka, Kt, rg, J, B}}: the INI holds no plant model",
         f"    pid: {cx.placeholder(f'axes.{name}.pid')}     # {{Kp, Ki, Kd, Kvff, Kaff}}; or replace plant and pid "
         "by closed_loop/tracking from feedopt identify (--servo-from)"]
    gains = [f"{g} = {cx.ini.get(s, g).value}" for s in present for g in ("P", "I", "D", "FF1", "FF2")
             if cx.ini.get(s, g) is not None]
    if gains:
        L.append(f"    # the INI's {', '.join(gains)} drive LinuxCNC's pid component, whose output "
                 "goes to a drive the INI does not describe: not usable as feedopt's pid alone")
    return L


def _axis_lines(cx: _Context, kind: str, name: str, letters: str, servo: dict, servo_from: str | None) -> list[str]:
    """One axis: servo model, limits (the tightest of [AXIS_L] and its joints) and travel."""
    rot = name in "ABC"
    joints = [j for j, c in enumerate(letters) if c == name]
    present = [s for s in [f"AXIS_{name}"] + [f"JOINT_{j}" for j in joints] if s in cx.ini.sections]
    if not present:
        raise InputError(cx.ini.source, None, f"axis {name} of {kind}: neither [AXIS_{name}] nor "
                         + (f"[JOINT_{joints[0]}]" if joints else "a joint") + " is in the INI")
    per = {key: [(s, x) for s in present if (x := cx.number(s, key)) is not None]
           for key in ("MIN_LIMIT", "MAX_LIMIT", "MAX_VELOCITY", "MAX_ACCELERATION", "MAX_JERK")}
    L = [f"  {name}:"] + _servo_lines(cx, name, present, servo, servo_from)
    scale = math.radians(cx.deg) if rot else cx.mm
    lim, why = {}, []
    for key, short in (("MAX_VELOCITY", "vmax"), ("MAX_ACCELERATION", "amax"), ("MAX_JERK", "jmax")):
        if per[key]:
            s, x = min(per[key], key=lambda sx: sx[1])
            lim[short] = _num(x * scale)
            why.append(f"{short} [{s}] {key} {_num(x)}")
        elif short != "jmax":
            lim[short] = cx.placeholder(f"axes.{name}.limits.{short}")
            why.append(f"{short}: no {key} in {', '.join(present)}")
    if "jmax" not in lim:
        lim["jmax"], reason = cx.jerk(lim["amax"], f"axes.{name}.limits.jmax")
        why.append(reason)
    L.append(f"    limits: {{vmax: {lim['vmax']}, amax: {lim['amax']}, jmax: {lim['jmax']}}}   "
             f"# {'rad' if rot else 'mm'}/s, /s^2, /s^3; {'; '.join(why)}")
    lo, hi = [x for _, x in per["MIN_LIMIT"]], [x for _, x in per["MAX_LIMIT"]]
    if lo and hi:
        t = cx.deg if rot else cx.mm
        L.append(f"    travel_{'deg' if rot else 'mm'}: [{_num(max(lo) * t)}, {_num(min(hi) * t)}]   # MIN_LIMIT, MAX_LIMIT")
    else:
        L.append("    # no travel: MIN_LIMIT and MAX_LIMIT are not both in the INI")
    return L


def _tangential_line(cx: _Context) -> str:
    """The tooltip limits from [TRAJ] (LinuxCNC's older names as a fallback)."""
    tan, why = {}, []
    for key, alt, short in (("MAX_LINEAR_VELOCITY", "MAX_VELOCITY", "vmax"),
                            ("MAX_LINEAR_ACCELERATION", "MAX_ACCELERATION", "amax"),
                            ("MAX_LINEAR_JERK", None, "jmax")):
        x, used = cx.number("TRAJ", key), key
        if x is None and alt:
            x, used = cx.number("TRAJ", alt), alt
        if x is not None:
            tan[short] = _num(x * cx.mm)
            why.append(f"{short} [TRAJ] {used} {_num(x)}")
        elif short != "jmax":
            tan[short] = cx.placeholder(f"tangential.{short}")
            why.append(f"{short}: not in [TRAJ]")
    if "jmax" not in tan:
        tan["jmax"], reason = cx.jerk(tan["amax"], "tangential.jmax")
        why.append(reason)
    return (f"tangential: {{vmax: {tan['vmax']}, amax: {tan['amax']}, jmax: {tan['jmax']}}}   "
            f"# tooltip mm/s, mm/s^2, mm/s^3; {'; '.join(why)}")


def machine_from_linuxcnc(ini_path: str | Path, jerk_from_accel_s: float | None = None,
                          contour_um: float | None = None, contour_mrad: float | None = None,
                          servo_from: str | None = None) -> MachineDraft:
    r"""The machine file of a LinuxCNC configuration.

    Read: [KINS] KINEMATICS (and the module's geometry from the INI's HALCMD lines), per axis
    letter [AXIS_L] and its [JOINT_n] (MIN_LIMIT, MAX_LIMIT, MAX_VELOCITY, MAX_ACCELERATION,
    MAX_JERK: the tighter of the two where both give one), [TRAJ] LINEAR_UNITS, ANGULAR_UNITS,
    MAX_LINEAR_VELOCITY, MAX_LINEAR_ACCELERATION (the tooltip limits) and [EMCMOT] SERVO_PERIOD.
    Linear values are converted to mm, rotary limits to rad, travel to degrees. What LinuxCNC
    does not hold is the placeholder ``FILL_ME`` (which ``feedopt validate`` refuses, naming the
    key) unless an option gives it: jerk :math:`j_{max} = a_{max} / T` (``jerk_from_accel_s``
    = T; an INI MAX_JERK wins), the contour limits, the servo models (``servo_from``).
    """
    jerk_s = _positive(jerk_from_accel_s, "--jerk-from-accel")
    cum = _positive(contour_um, "--contour-um")
    cmrad = _positive(contour_mrad, "--contour-mrad")
    servo = _servo_models(servo_from)
    ini = read_ini(ini_path)
    module, letters, info, args, kins_line = _kinematics(ini)
    kind = info.kind if info else ("xyz" if "Z" in letters else "xy")
    names = _TYPE_AXES[kind] or {"xyzac-trt-kins": "XYZAC", "5axiskins": "XYZBC"}[_module_key(module)]
    lin, lin_text = _units(ini, "LINEAR_UNITS", _LINEAR_UNITS, "linear")
    rotary = any(a in "ABC" for a in names)
    ang, ang_text = _units(ini, "ANGULAR_UNITS", _ANGULAR_UNITS, "angular") if rotary else (1.0, None)
    src = Path(ini_path).name
    cx = _Context(ini, src, 1.0 / lin, 1.0 / ang, jerk_s, list(ini.warnings))
    L = _header(cx, lin_text, ang_text, Path(ini_path).stem)
    L += _kinematics_lines(cx, kind, module, letters, info, args, kins_line)
    sp = cx.number("EMCMOT", "SERVO_PERIOD")
    if sp is None:
        cx.warnings.append(f"{src}: [EMCMOT] SERVO_PERIOD is missing: LinuxCNC's default 1000000 ns is written")
        sp = 1_000_000.0
    L.append(f"servo_period_s: {_num(sp * 1e-9)}   # [EMCMOT] SERVO_PERIOD = {_num(sp)} ns")
    L.append("axes:")
    for name in names:
        L += _axis_lines(cx, module if kind == "chain" else kind, name, letters, servo, servo_from)
    L.append(_tangential_line(cx))
    L.append("contour:")
    L.append(f"  position_mm: {_num(cum / 1000) if cum else cx.placeholder('contour.position_mm')}   "
             + ("# --contour-um" if cum else "# the tool tip's contour-error limit; LinuxCNC holds none"))
    if rotary:
        L.append(f"  orientation_rad: {_num(cmrad / 1000) if cmrad else cx.placeholder('contour.orientation_rad')}   "
                 + ("# --contour-mrad" if cmrad else "# the tool axis's contour-error limit; LinuxCNC holds none"))
    hal = [v.value for k in ("HALFILE", "POSTGUI_HALFILE") for v in ini.all("HAL", k)
           if not v.value.startswith("LIB:")]
    if info and hal:
        cx.warnings.append(f"{src}: the HAL files {', '.join(hal)} are not read: a {module} pin they set "
                           "overrides the geometry written (from the INI's HALCMD lines or LinuxCNC's defaults)")
    return MachineDraft("\n".join(L) + "\n", kind, tuple(cx.placeholders), tuple(cx.warnings))
