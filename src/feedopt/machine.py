"""Machine files: YAML -> validated :class:`Machine` (kinematics, per-axis servo and limits).

Every error names the file, the line and the field, and says what a valid value looks like.
"""
from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import yaml

from . import servo
from .errors import FeedoptError, InputError
from .kinematics import Chain, Kinematics, Rotary, preset_chain

KINEMATICS_AXES = {
    "xyz": ("X", "Y", "Z"),
    "xy": ("X", "Y"),
    "ac-table": ("X", "Y", "Z", "A", "C"),
    "bc-table": ("X", "Y", "Z", "B", "C"),
    "ab-table": ("X", "Y", "Z", "A", "B"),
    "ac-head": ("X", "Y", "Z", "A", "C"),
    "bc-head": ("X", "Y", "Z", "B", "C"),
    "b-head-c-table": ("X", "Y", "Z", "B", "C"),
}
#: kinematics.type values: the above and ``chain`` (axes named by its rotaries)
KINEMATICS_TYPES = (*KINEMATICS_AXES, "chain")
_OFFSET_KEYS = {"ac-table": ("L_ac_z", "L_tya_z"), "bc-table": ("L_bc_z", "L_tyb_z")}
#: the geometry keys every five-axis type accepts (LinuxCNC's rot-point, offset, tool-offset)
_GEOMETRY_KEYS = ("rot_point_mm", "axis_offset_mm", "tool_length_mm")
_KIN_KEYS = ("type", "L_ac_z", "L_tya_z", "L_bc_z", "L_tyb_z", "tilt_branch", "singular_tilt_rad",
             *_GEOMETRY_KEYS, "rotaries")
_ROTARY_KEYS = ("name", "side", "direction", "point_mm", "sign", "zero_deg")

_TOP_KEYS = ("name", "description", "kinematics", "servo_period_s", "axes", "tangential", "contour")
_AXIS_KEYS = ("plant", "pid", "closed_loop", "tracking", "limits", "travel_mm", "travel_deg")
_PLANT_KEYS = ("Ka", "Kt", "rg", "J", "B")
_PID_KEYS = ("Kp", "Ki", "Kd")
#: optional feed-forward gains of the reference's velocity and acceleration (LinuxCNC's FF1, FF2)
_FF_KEYS = ("Kvff", "Kaff")
#: a feed-forward gain past the plant's B/K or J/K by more than this fraction gets a warning
FF_OVER_TOL = 0.01
#: what a machine file may hold where a value is still to be filled in (feedopt machine
#: from-linuxcnc writes it for what a LinuxCNC configuration does not hold)
PLACEHOLDER = "FILL_ME"
_TRACK_KEYS = ("K1", "K2", "K3")
_CLOSED_LOOP_KEYS = ("num", "den")
#: a given closed loop G(s) must have |G(0) - 1| below this (a position loop follows a constant)
CLOSED_LOOP_DC_TOL = 0.01
_LIMIT_KEYS = ("vmax", "amax", "jmax")
_CONTOUR_KEYS = ("position_mm", "orientation_rad", "model")
#: analytic contour-error models: the K1..K3 series through the Jacobians (docs/model.md section 6,
#: every machine) or Dong's steady-circle two-axis model (thesis chapter 3, xy/xyz machines)
CONTOUR_MODELS = ("series", "two-axis")


@dataclass(frozen=True)
class Limits:
    """Velocity, acceleration and jerk bounds (mm or rad based, per second)."""

    vmax: float
    amax: float
    jmax: float


@dataclass(frozen=True)
class Axis:
    """One machine axis: limits, servo model and tracking-error coefficients.

    ``num``/``den`` are the closed-loop G(s): the file's ``closed_loop`` if given, else from
    ``plant`` + ``pid`` (None when only K1..K3 were given). ``K`` = (K1, K2, K3) as used by the
    contour-error model: the file's ``tracking`` if given, else the Maclaurin series of G.
    ``gain`` is K = Ka Kt rg (None without a plant); ``travel`` in mm or rad.
    """

    name: str
    rotary: bool
    limits: Limits
    K: tuple[float, float, float]
    num: tuple[float, ...] | None = None
    den: tuple[float, ...] | None = None
    gain: float | None = None
    travel: tuple[float, float] | None = None
    #: K came from the file's ``tracking`` (identified) rather than from G(s)
    K_from_file: bool = False
    #: velocity and acceleration feed-forward gains of ``pid`` (0 without feed-forward)
    Kvff: float = 0.0
    Kaff: float = 0.0

    @property
    def unit(self) -> str:
        return "rad" if self.rotary else "mm"

    @property
    def bandwidth_rad_s(self) -> float | None:
        return servo.bandwidth(self.num, self.den) if self.num is not None else None


@dataclass(frozen=True)
class Machine:
    """A validated machine file."""

    name: str
    source: str
    kinematics: Kinematics
    axes: tuple[Axis, ...]
    tangential: Limits
    contour_position_mm: float
    contour_orientation_rad: float
    servo_period_s: float
    #: analytic contour-error model, one of CONTOUR_MODELS
    contour_model: str = "series"
    #: how the optimizer predicts each axis's tracking error: "response" (the loop's own
    #: response along the time law, response.py) or "series" (K1..K3, docs/model.md section 4)
    tracking_model: str = "response"
    #: things in the file that are valid but probably not meant (e.g. over-compensating
    #: feed-forward), for the commands to print
    warnings: tuple[str, ...] = ()

    def axis(self, name: str) -> Axis:
        for a in self.axes:
            if a.name == name:
                return a
        raise KeyError(name)

    @property
    def axis_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.axes)

    def limit_array(self, field: str) -> np.ndarray:
        """One limit (``vmax``, ``amax`` or ``jmax``) for every axis, in axis order."""
        return np.array([getattr(a.limits, field) for a in self.axes])

    @property
    def K_matrix(self) -> np.ndarray:
        """(k, 3) array of K1, K2, K3 per axis."""
        return np.array([a.K for a in self.axes])


# -- YAML with line numbers ---------------------------------------------------------------
class _LineDict(dict):
    """A mapping that remembers the line of each key and of itself."""

    lines: dict
    line: int


class _Loader(yaml.SafeLoader):
    def construct_object(self, node, deep=False):
        # PyYAML's scalar constructors let Python errors out for some malformed values
        # (2001-02-30, !!int x, !!timestamp x, an int of over 4300 digits): make them YAML errors.
        try:
            return super().construct_object(node, deep=deep)
        except (ValueError, TypeError, AttributeError, OverflowError):
            value = node.value if isinstance(node, yaml.ScalarNode) else ""
            shown = value if len(value) <= 40 else value[:37] + "..."
            raise yaml.constructor.ConstructorError(
                None, None, f"cannot read {shown!r} as {node.tag.rsplit(':', 1)[-1]}",
                node.start_mark) from None


def _construct_mapping(loader, node):
    loader.flatten_mapping(node)
    d = _LineDict()
    d.lines = {}
    d.line = node.start_mark.line + 1
    for knode, vnode in node.value:
        key = loader.construct_object(knode, deep=True)
        try:
            hash(key)
        except TypeError:
            raise InputError(loader.name, knode.start_mark.line + 1,
                             "a key must be a plain value, not a list or mapping") from None
        if key in d:
            raise InputError(loader.name, knode.start_mark.line + 1, f"duplicate key {key!r}")
        d[key] = loader.construct_object(vnode, deep=True)
        d.lines[key] = knode.start_mark.line + 1
    return d


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


class _Ctx:
    def __init__(self, path: str):
        self.path = path
        self.warnings: list[str] = []

    def fail(self, node, key, message):
        line = node.lines.get(key, node.line) if isinstance(node, _LineDict) else None
        raise InputError(self.path, line, message)

    def mapping(self, parent, key, where, allowed, required=()):
        node = parent[key] if key is not None else parent
        if not isinstance(node, dict):
            self.fail(parent, key, f"{where}: expected a mapping of {', '.join(allowed)}")
        for k in node:
            if k not in allowed:
                hint = difflib.get_close_matches(str(k), allowed, n=1, cutoff=0.5)
                extra = f"; did you mean {hint[0]!r}?" if hint else f"; valid keys: {', '.join(allowed)}"
                shown = k if isinstance(k, str) and k.isprintable() else repr(k)
                self.fail(node, k, f"unknown key {where + '.' if where else ''}{shown}{extra}")
        for k in required:
            if k not in node:
                # the document itself has no key path to name
                self.fail(node, None, f"{where}: missing {k!r}" if where else f"missing top-level key {k!r}")
        return node

    def number(self, node, key, where, positive=True, allow_zero=False):
        v = node[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(node, key, f"{where}.{key}: expected a number, got {v!r}")
        try:
            v = float(v)
        except OverflowError:  # an int beyond the float range
            self.fail(node, key, f"{where}.{key}: must be finite, got an integer too large "
                      "for a float")
        if not math.isfinite(v):
            self.fail(node, key, f"{where}.{key}: must be finite, got {v}")
        if positive and (v < 0 or (v == 0 and not allow_zero)):
            self.fail(node, key, f"{where}.{key}: must be {'>= 0' if allow_zero else 'positive'}, got {v:g}")
        return v


def load_machine(path: str | Path) -> Machine:
    """Read and validate a machine file; raises :class:`InputError` naming file, line and field."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(str(p), None, "machine file not found") from None
    except UnicodeDecodeError as exc:
        line = exc.object[:exc.start].count(b"\n") + 1
        raise InputError(str(p), line, f"byte 0x{exc.object[exc.start]:02x} is not UTF-8 text "
                         "(a machine file is YAML text)") from None
    except OSError as exc:
        raise InputError(str(p), None, f"cannot read machine file: {exc}") from None
    return parse_machine(text, str(p))


def parse_machine(text: str, source: str = "<machine>") -> Machine:
    """Validate machine-file YAML text (see :func:`load_machine`)."""
    loader = None
    try:
        loader = _Loader(text)  # refuses non-printable characters already
        loader.name = source
        doc = loader.get_single_data()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        raise InputError(source, mark.line + 1 if mark else None,
                         "YAML syntax error: " + " ".join(str(exc.problem or exc.context).split())
                         ) from None
    except yaml.reader.ReaderError as exc:
        line = text.count("\n", 0, exc.position) + 1 if isinstance(exc.position, int) else None
        ch = f"U+{exc.character:04X}" if isinstance(exc.character, int) else repr(exc.character)
        raise InputError(source, line, f"character {ch} is not allowed in YAML "
                         "(is this a machine file?)") from None
    except yaml.YAMLError as exc:
        raise InputError(source, None, "YAML error: " + " ".join(str(exc).split())) from None
    finally:
        if loader is not None:
            loader.dispose()
    ctx = _Ctx(source)
    if not isinstance(doc, dict):
        raise InputError(source, None, "a machine file is a YAML mapping with keys "
                         + ", ".join(_TOP_KEYS))
    _refuse_placeholders(source, doc)
    ctx.mapping(doc, None, "", _TOP_KEYS, required=("kinematics", "axes", "tangential", "contour",
                                                      "servo_period_s"))
    kin_node = doc["kinematics"]
    if isinstance(kin_node, str):
        kind, kin_node = kin_node, _LineDict({"type": kin_node})
        kin_node.lines, kin_node.line = {"type": doc.lines["kinematics"]}, doc.lines["kinematics"]
    else:
        ctx.mapping(doc, "kinematics", "kinematics", _KIN_KEYS, required=("type",))
        kind = kin_node["type"]
    if not isinstance(kind, str) or kind not in KINEMATICS_TYPES:
        hint = difflib.get_close_matches(str(kind), list(KINEMATICS_TYPES), n=1, cutoff=0.4)
        ctx.fail(kin_node, "type", f"kinematics.type {kind!r} is not one of "
                 f"{', '.join(KINEMATICS_TYPES)}" + (f"; did you mean {hint[0]!r}?" if hint else ""))
    for k in kin_node:
        if k.startswith("L_") and k not in _OFFSET_KEYS.get(kind, ()):
            ctx.fail(kin_node, k, f"kinematics.{k} does not apply to {kind}"
                     + (f" (its offsets are {', '.join(_OFFSET_KEYS[kind])})" if kind in _OFFSET_KEYS else ""))
        if kind in ("xy", "xyz") and k in (*_GEOMETRY_KEYS, "tilt_branch", "singular_tilt_rad", "rotaries"):
            ctx.fail(kin_node, k, f"kinematics.{k} does not apply to {kind} (it has no rotary axes)")
        if k == "rotaries" and kind != "chain":
            ctx.fail(kin_node, k, f"kinematics.rotaries applies to type: chain; {kind} names its own rotaries")
        if kind == "chain" and k in ("rot_point_mm", "axis_offset_mm"):
            ctx.fail(kin_node, k, f"kinematics.{k} does not apply to type: chain "
                     "(give each rotary its point_mm)")
    offsets = tuple(ctx.number(kin_node, k, "kinematics", positive=False) if k in kin_node else 0.0
                    for k in _OFFSET_KEYS.get(kind, ()))
    branch = kin_node.get("tilt_branch", None)
    if branch not in (None, "auto", "positive", "negative"):
        ctx.fail(kin_node, "tilt_branch", f"kinematics.tilt_branch must be auto, positive or negative, "
                 f"got {branch!r}")
    sing = ctx.number(kin_node, "singular_tilt_rad", "kinematics") if "singular_tilt_rad" in kin_node else 1e-5
    chain = _parse_chain(ctx, kin_node, kind, offsets) if kind not in ("xy", "xyz") else None
    kin0 = Kinematics(kind, offsets or (0.0, 0.0), chain=chain)
    if chain is not None:
        try:
            kin0.frame
        except ValueError as exc:
            ctx.fail(kin_node, "rotaries", f"kinematics.rotaries: {exc}")
    axis_names = kin0.axis_names

    period = ctx.number(doc, "servo_period_s", "")
    if period > 0.1:
        ctx.fail(doc, "servo_period_s", f"servo_period_s = {period:g} s is not a servo period "
                 "(it is in seconds: 1 kHz is 0.001)")

    axes_node = ctx.mapping(doc, "axes", "axes", axis_names)
    axes = []
    for name in axis_names:
        if name not in axes_node:
            ctx.fail(axes_node, None, f"axes: axis {name} is missing ({kind} machines need "
                     f"{', '.join(axis_names)})")
        axes.append(_parse_axis(ctx, axes_node, name, rotary=name in "ABC"))

    # The branch (the sign of the tool axis's angle from the spin axis; the sign of A or B on
    # ac/bc tables and heads): `auto` (the default) prefers the branch holding the tilt's zero
    # reading (the positive one where zero is the pole; ab-table: the negative one, A in
    # [-90, 90] deg) unless the tilt travel has no side on it, and switches it per segment and
    # at pole crossings where that keeps C continuous and the travel allows it
    # (kinematics.plan_branches); `positive` / `negative` fix it.
    tilt_sign, travel = 1, None
    if chain is not None:
        tz = kin0.tilt_zero
        travel = axes[3].travel
        tilt_sign = -1 if tz > 0 else 1
        if branch == "negative":
            tilt_sign = -1
        elif branch == "positive":
            tilt_sign = 1
        elif travel is not None and travel[1] <= tz:
            tilt_sign = -1
        elif travel is not None and travel[0] >= tz:
            tilt_sign = 1
    kin = Kinematics(kind, offsets or (0.0, 0.0), tilt_sign, sing, travel,
                     branch in ("positive", "negative"), chain)

    tan = ctx.mapping(doc, "tangential", "tangential", _LIMIT_KEYS, required=_LIMIT_KEYS)
    tangential = Limits(*(ctx.number(tan, k, "tangential") for k in _LIMIT_KEYS))
    con = ctx.mapping(doc, "contour", "contour", _CONTOUR_KEYS, required=("position_mm",))
    cpos = ctx.number(con, "position_mm", "contour")
    if kin.five_axis and "orientation_rad" not in con:
        ctx.fail(con, None, "contour: missing 'orientation_rad' (needed for 5-axis machines)")
    cori = ctx.number(con, "orientation_rad", "contour") if "orientation_rad" in con else math.inf
    model = con.get("model", "series")
    if model not in CONTOUR_MODELS:
        ctx.fail(con, "model", f"contour.model: expected one of {', '.join(CONTOUR_MODELS)}, got {model!r}")
    name = doc.get("name", Path(source).stem)
    machine = Machine(str(name), source, kin, tuple(axes), tangential, cpos, cori, period)
    problem = contour_model_problem(machine, model)
    if problem:
        ctx.fail(con, "model", f"contour.model: {problem}")
    return replace(machine, contour_model=model, warnings=tuple(ctx.warnings))


#: what to fill in, by the key holding a placeholder (the last part of its path)
_PLACEHOLDER_HINTS = {
    "plant": "the plant {Ka, Kt, rg, J, B} (docs/model.md section 4), or delete plant and pid and give "
             "closed_loop {num, den} or tracking {K1, K2, K3} (feedopt identify writes both)",
    "pid": "the PID gains {Kp, Ki, Kd} (optional feed-forward Kvff, Kaff), or delete plant and pid and "
           "give closed_loop {num, den} or tracking {K1, K2, K3} (feedopt identify writes both)",
    "closed_loop": "the closed loop G(s) {num, den}, highest power first (feedopt identify writes it)",
    "tracking": "the tracking-error coefficients {K1, K2, K3} (feedopt identify writes them)",
    "jmax": "the jerk limit (per second^3; e.g. amax / 0.05 s)",
    "amax": "the acceleration limit",
    "vmax": "the velocity limit",
    "position_mm": "the contour-error limit of the tool tip in mm (e.g. 0.02 for 20 um)",
    "orientation_rad": "the contour-error limit of the tool axis in rad (e.g. 0.001)",
    "servo_period_s": "the servo period in seconds (1 kHz is 0.001)",
}
#: the keys the placeholder check looks at (besides axis names): the schema's own
_PLACEHOLDER_KEYS = frozenset(_TOP_KEYS + _AXIS_KEYS + _PLANT_KEYS + _PID_KEYS + _FF_KEYS + _TRACK_KEYS
                              + _CLOSED_LOOP_KEYS + _LIMIT_KEYS + _CONTOUR_KEYS
                              + ("type", "L_ac_z", "L_tya_z", "L_bc_z", "L_tyb_z", "tilt_branch",
                                 "singular_tilt_rad", "rot_point_mm", "axis_offset_mm", "tool_length_mm"))
#: keys where an explicit null means "not given" rather than a placeholder
_NULL_ALLOWED = ("name", "description", "tilt_branch")


def _refuse_placeholders(source: str, doc) -> None:
    """Refuse the first placeholder (``FILL_ME``, or null in a key that needs a value), by
    line, naming its key and what to fill in."""
    found = []
    seen = set()   # YAML anchors can make a node contain itself

    def walk(node, path):
        if isinstance(node, (dict, list)):
            if id(node) in seen:
                return
            seen.add(id(node))
        if isinstance(node, dict):
            for k, v in node.items():
                where = f"{path}.{k}" if path else str(k)
                line = node.lines.get(k) if isinstance(node, _LineDict) else None
                if k not in _PLACEHOLDER_KEYS and path != "axes":
                    continue      # an unknown key: the schema check names it (with a suggestion)
                if v == PLACEHOLDER or (v is None and k not in _NULL_ALLOWED):
                    found.append((line or 0, where, str(k)))
                else:
                    walk(v, where)
        elif isinstance(node, list):
            for i, v in enumerate(node):
                if v == PLACEHOLDER or v is None:
                    found.append((0, f"{path}[{i}]", path.rsplit(".", 1)[-1]))
                else:
                    walk(v, f"{path}[{i}]")

    walk(doc, "")
    if not found:
        return
    line, where, key = min(found, key=lambda f: (f[0] == 0, f[0]))
    more = f" ({len(found) - 1} more placeholder{'s' if len(found) > 2 else ''} after it)" if len(found) > 1 else ""
    raise InputError(source, line or None, f"{where}: placeholder, fill in "
                     f"{_PLACEHOLDER_HINTS.get(key, 'a value')}{more}")


def _vector(ctx, node, key, where, unit=False) -> tuple[float, float, float]:
    v = node[key]
    if not isinstance(v, list) or len(v) != 3:
        ctx.fail(node, key, f"{where}.{key}: expected a list of three numbers [x, y, z], got {v!r}")
    out = []
    for i, x in enumerate(v):
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
            ctx.fail(node, key, f"{where}.{key}[{i}]: expected a finite number, got {x!r}")
        out.append(float(x))
    if unit:
        n = math.sqrt(sum(x * x for x in out))
        if n < 1e-9:
            ctx.fail(node, key, f"{where}.{key}: a direction must not be zero")
        out = [x / n for x in out]
        # snap round-off so that [1, 0, 0] and the like stay exact
        out = [float(round(x)) if abs(x - round(x)) < 1e-15 else x for x in out]
    return tuple(out)


def _parse_chain(ctx, kin_node, kind, offsets) -> Chain:
    """The rotaries: a preset with the shared geometry keys, or an explicit ``type: chain`` list."""
    where = "kinematics"
    tool = ctx.number(kin_node, "tool_length_mm", where, positive=False) if "tool_length_mm" in kin_node else 0.0
    if kind != "chain":
        rp = _vector(ctx, kin_node, "rot_point_mm", where) if "rot_point_mm" in kin_node else (0.0, 0.0, 0.0)
        ao = _vector(ctx, kin_node, "axis_offset_mm", where) if "axis_offset_mm" in kin_node else (0.0, 0.0, 0.0)
        return preset_chain(kind, offsets or (0.0, 0.0), rp, ao, tool)
    if "rotaries" not in kin_node:
        ctx.fail(kin_node, None, "kinematics: type: chain needs 'rotaries', a list of two "
                 "{name, side, direction, point_mm, sign, zero_deg}")
    lst = kin_node["rotaries"]
    if not isinstance(lst, list) or len(lst) != 2:
        ctx.fail(kin_node, "rotaries", "kinematics.rotaries: expected a list of two rotaries "
                 "(table ones from the machine base to the part, then head ones from the ram to the tool)")
    rots = []
    for i, node in enumerate(lst):
        w = f"kinematics.rotaries[{i}]"
        if not isinstance(node, dict):
            ctx.fail(kin_node, "rotaries", f"{w}: expected a mapping of {', '.join(_ROTARY_KEYS)}")
        ctx.mapping(node, None, w, _ROTARY_KEYS, required=("name", "side", "direction"))
        name = node["name"]
        if name not in ("A", "B", "C"):
            ctx.fail(node, "name", f"{w}.name: expected A, B or C, got {name!r}")
        if any(r.name == name for r in rots):
            ctx.fail(node, "name", f"{w}.name: rotary {name} is listed twice")
        side = node["side"]
        if side not in ("table", "head"):
            ctx.fail(node, "side", f"{w}.side: expected table or head, got {side!r}")
        direction = _vector(ctx, node, "direction", w, unit=True)
        point = _vector(ctx, node, "point_mm", w) if "point_mm" in node else (0.0, 0.0, 0.0)
        sign = node.get("sign", 1)
        if sign not in (1, -1) or isinstance(sign, bool):
            ctx.fail(node, "sign", f"{w}.sign: expected 1 or -1, got {sign!r}")
        zero = math.radians(ctx.number(node, "zero_deg", w, positive=False)) if "zero_deg" in node else 0.0
        rots.append(Rotary(name, direction, point, int(sign), side, zero))
    # chain order: the table side first (base to part), then the head side (ram to tool)
    rots.sort(key=lambda r: 0 if r.side == "table" else 1)
    return Chain(tuple(rots), tool)


def contour_model_problem(machine: Machine, model: str) -> str | None:
    """Why ``model`` cannot predict this machine's contour error, or None when it can."""
    if model != "two-axis":
        return None
    if machine.kinematics.five_axis:
        return (f"the two-axis model needs an xy or xyz machine; {machine.name} is "
                f"{machine.kinematics.kind} (use the series model)")
    for a in machine.axes:
        if a.num is None:
            return f"the two-axis model needs each axis's G(s) (plant + pid or closed_loop); {a.name} has only tracking"
        try:
            servo.MagnitudeDefect(a.num, a.den)
        except ValueError as exc:
            return f"the two-axis model cannot use {a.name}'s G(s): {exc}"
    return None


def with_contour_model(machine: Machine, model: str | None) -> Machine:
    """The machine with another contour model (None keeps the machine file's); FeedoptError
    when the model does not apply."""
    if model is None or model == machine.contour_model:
        return machine
    if model not in CONTOUR_MODELS:
        raise FeedoptError(f"unknown contour model {model!r} (expected one of {', '.join(CONTOUR_MODELS)})")
    problem = contour_model_problem(machine, model)
    if problem:
        raise FeedoptError(f"{machine.source}: {problem}")
    return replace(machine, contour_model=model)


#: --tracking-model choices: the loop's response, the Maclaurin series (two names), fitted K
TRACKING_MODELS = ("response", "series", "maclaurin", "fitted")


def with_tracking_model(machine: Machine, model: str) -> Machine:
    """The machine as the optimizer should predict its tracking errors with ``model`` (one of
    TRACKING_MODELS): "fitted" replaces K1..K3 by a band fit and plans with the series."""
    if model not in TRACKING_MODELS:
        raise FeedoptError(f"unknown tracking model {model!r} (expected one of {', '.join(TRACKING_MODELS)})")
    if model == "fitted":
        from .identify import band_fitted_machine

        machine = band_fitted_machine(machine)
    return replace(machine, tracking_model="response" if model == "response" else "series")


def _parse_axis(ctx: _Ctx, axes_node, name: str, rotary: bool) -> Axis:
    where = f"axes.{name}"
    node = ctx.mapping(axes_node, name, where, _AXIS_KEYS, required=("limits",))
    lim = ctx.mapping(node, "limits", where + ".limits", _LIMIT_KEYS, required=_LIMIT_KEYS)
    limits = Limits(*(ctx.number(lim, k, where + ".limits") for k in _LIMIT_KEYS))
    travel = None
    tkey = "travel_deg" if rotary else "travel_mm"
    wrong = "travel_mm" if rotary else "travel_deg"
    if wrong in node:
        ctx.fail(node, wrong, f"{where}: a {'rotary' if rotary else 'linear'} axis takes {tkey}, not {wrong}")
    if tkey in node:
        t = node[tkey]
        if (not isinstance(t, list) or len(t) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in t)
                or not t[0] < t[1]):
            ctx.fail(node, tkey, f"{where}.{tkey}: expected [min, max] with min < max, got {t!r}")
        if not all(_finite(v) for v in t):
            ctx.fail(node, tkey, f"{where}.{tkey}: the travel limits must be finite numbers within the float range")
        travel = (math.radians(t[0]), math.radians(t[1])) if rotary else (float(t[0]), float(t[1]))

    num = den = gain = None
    if "plant" in node or "pid" in node:
        for k in ("plant", "pid"):
            if k not in node:
                ctx.fail(node, None, f"{where}: missing {k!r} (plant and pid go together)")
        pl = ctx.mapping(node, "plant", where + ".plant", _PLANT_KEYS, required=_PLANT_KEYS)
        pid = ctx.mapping(node, "pid", where + ".pid", _PID_KEYS + _FF_KEYS, required=_PID_KEYS)
        Ka, Kt, rg, J = (ctx.number(pl, k, where + ".plant") for k in ("Ka", "Kt", "rg", "J"))
        B = ctx.number(pl, "B", where + ".plant", allow_zero=True)
        Kp = ctx.number(pid, "Kp", where + ".pid")
        Ki = ctx.number(pid, "Ki", where + ".pid", allow_zero=True)
        Kd = ctx.number(pid, "Kd", where + ".pid", allow_zero=True)
        Kvff, Kaff = (ctx.number(pid, k, where + ".pid", allow_zero=True) if k in pid else 0.0
                      for k in _FF_KEYS)
        _feedforward_warnings(ctx, where, Ka * Kt * rg, J, B, Kvff, Kaff)
        num, den = servo.pid_closed_loop(Ka, Kt, rg, J, B, Kp, Ki, Kd, Kvff, Kaff)
        if not _stable(ctx, node, "pid", where, den):
            pls = ", ".join(f"{p.real:.4g}{p.imag:+.4g}j" for p in servo.poles(den))
            ctx.fail(node, "pid", f"{where}: the closed loop is unstable (poles {pls}); "
                     "every pole needs a negative real part: check the gains and plant")
        gain = Ka * Kt * rg
    if "closed_loop" in node:
        # an identified (or otherwise known) G(s) replaces the one of plant + pid
        num, den = _parse_closed_loop(ctx, node, where)
    if "tracking" in node:
        # identified K1..K3 override the Maclaurin coefficients of G(s)
        tr = ctx.mapping(node, "tracking", where + ".tracking", _TRACK_KEYS, required=_TRACK_KEYS)
        K = tuple(ctx.number(tr, k, where + ".tracking", positive=False) for k in _TRACK_KEYS)
    elif num is not None:
        K = servo.tracking_coefficients(num, den)
    else:
        ctx.fail(node, None, f"{where}: needs a servo model: plant + pid, closed_loop (num, den), "
                 "or tracking (K1, K2, K3)")
    ff = (Kvff, Kaff) if "pid" in node else (0.0, 0.0)
    return Axis(name, rotary, limits, K, None if num is None else tuple(float(v) for v in num),
                None if den is None else tuple(float(v) for v in den), gain, travel, "tracking" in node,
                *ff)


def _feedforward_warnings(ctx: _Ctx, where: str, K: float, J: float, B: float, Kvff: float,
                          Kaff: float) -> None:
    r"""Warn about feed-forward past full compensation. The error is
    :math:`E/R = s^2 ((J - K K_{aff}) s + (B - K K_{vff})) / \mathrm{den}(s)`: past
    :math:`K_{vff} = B/K` the axis leads a ramp (K2 < 0), past :math:`K_{aff} = J/K` the
    inertia term changes sign. Both are valid loops (same poles), so they are warnings."""
    for key, gain, plant_key, full, what in (
            ("Kvff", Kvff, "B", B / K, "friction: the axis runs ahead of a ramp (K2 < 0)"),
            ("Kaff", Kaff, "J", J / K, "inertia: the error's s^3 term changes sign")):
        if gain > full * (1.0 + FF_OVER_TOL):
            ctx.warnings.append(
                f"{ctx.path}: {where}.pid.{key} = {gain:.6g} exceeds {plant_key}/K = {full:.6g}"
                + (f" by {gain / full - 1:.1%}" if full > 0 else "")
                + f": the feed-forward over-compensates {what}")


def _finite(v) -> bool:
    try:
        return math.isfinite(float(v))
    except OverflowError:  # an int beyond the float range
        return False


def _stable(ctx: _Ctx, node, key: str, where: str, den: np.ndarray) -> bool:
    """Whether the loop's poles all lie left of the imaginary axis; coefficients whose
    polynomial cannot be solved in floating point are an error of the file."""
    try:
        with np.errstate(all="ignore"):
            poles = servo.poles(den)
        ok = bool(np.all(np.isfinite(poles))) and poles.size == den.size - 1
    except (np.linalg.LinAlgError, ValueError, FloatingPointError):
        ok = False
    if not ok:
        ctx.fail(node, key, f"{where}: the closed loop's poles cannot be computed from these values "
                 "(coefficients out of floating-point range?): check the plant, gains or polynomial")
    return bool(np.all(poles.real < 0))


def _parse_closed_loop(ctx: _Ctx, node, where: str) -> tuple[np.ndarray, np.ndarray]:
    """``closed_loop: {num, den}``: a proper, stable, continuous-time G(s) with G(0) close to 1."""
    w = where + ".closed_loop"
    cl = ctx.mapping(node, "closed_loop", w, _CLOSED_LOOP_KEYS, required=_CLOSED_LOOP_KEYS)
    polys = {}
    for k in _CLOSED_LOOP_KEYS:
        v = cl[k]
        if (not isinstance(v, list) or not v
                or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in v)):
            ctx.fail(cl, k, f"{w}.{k}: expected a list of numbers (polynomial coefficients in s, "
                     f"highest power first), got {v!r}")
        if not all(_finite(c) for c in v):
            ctx.fail(cl, k, f"{w}.{k}: coefficients must be finite numbers within the float range")
        polys[k] = np.trim_zeros(np.array(v, dtype=float), "f")
    num, den = polys["num"], polys["den"]
    if den.size < 2:
        ctx.fail(cl, "den", f"{w}.den: needs degree 1 or more (a dynamic loop), got {cl['den']!r}")
    if num.size == 0 or num.size > den.size:
        ctx.fail(cl, "num", f"{w}.num: G(s) must be proper and nonzero (degree of num <= degree of den "
                 f"= {den.size - 1}), got {cl['num']!r}")
    if not _stable(ctx, cl, "den", w, den):
        pls = ", ".join(f"{p.real:.4g}{p.imag:+.4g}j" for p in servo.poles(den))
        ctx.fail(cl, "den", f"{w}: G(s) is unstable (poles {pls}); every pole needs a negative real part")
    g0 = num[-1] / den[-1]
    if not abs(g0 - 1.0) <= CLOSED_LOOP_DC_TOL:
        ctx.fail(cl, "num", f"{w}: G(0) = num(0)/den(0) = {g0:.6g}, but a position loop has G(0) = 1 "
                 f"(within {CLOSED_LOOP_DC_TOL:g}): check the last coefficients of num and den")
    return num, den
