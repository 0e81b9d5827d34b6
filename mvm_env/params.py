"""Car parameters: one frozen dataclass per structural unit of the paper, plus lookup tables.

Defaults and their provenance are those of ``docs/parameters.md``; each field carries a
``source`` ("paper", "derived" or "estimate") and a unit in its metadata, so a team with
measured values knows what to replace first. Per-wheel masses and inertias are given per
wheel; the physics works with the axle (two wheels) as the paper's structural unit.

    >>> p = CarParams()                      # the default car
    >>> p6 = p.replace(i12=6.0)              # change one value, keep the rest
    >>> p.to_toml("car.toml"); CarParams.from_toml("car.toml") == p
    True

Validation. Every numeric field has an allowed range (``Range`` in the field's metadata,
``allowed_ranges()``, and the TOML comments): finite, and physically meaningful for a car on
four tyres driven by a DC motor, from an eco-marathon prototype (~25 kg, 0.24 m wheels) to a
heavy van (5 t, 1 m wheels), on the Moon or Jupiter. A value outside raises ParameterError
naming the field, the value and the allowed range. The ranges are not the numerical
comfort zone of the integrator: a stiff car inside them (e.g. R_s = 17.69 ohm, a 4 t car on
a 2 cm slip floor) is for the integrator to step through correctly or to refuse with a
PhysicsError. On top, whole-car rules: the four wheels weigh less than the car, the CoG is
low enough for the load-transfer loop, a wheel's inertia is at most m R^2 (its mass at the
tyre radius), the motor tables cover the largest current, and the
Pacejka curve is a friction curve (checked before the ranges of c2 and c4, as it names the
actual problem). Tables hold 2 to 10,000 finite knots with strictly increasing x within
|x| <= 1e8 and y in the table's range (inductances in (0, 1] H, M_res in [0, 1000] N*m, mu_roll
in [0, 1]). Arithmetic errors of the checks (overflow, division by zero) are ParameterErrors.

    Field (unit)               allowed           why
    motor.R_s, R_r (ohm)       [1e-4, 100]       windings of a large to a small motor
    motor.J_r (kg*m^2)         [1e-5, 5]         rotor inertia, small motor to large traction
    battery.V_batt (V)         [1, 1000]         up to an 800 V EV pack
    battery.R_batt, R_wire     [0, 10] ohm       0: ideal source / wiring
    powertrain.i12 (-)         [0.5, 50]         z2/z1 of a real chain drive
    powertrain.eta (-)         (0, 1]            an efficiency
    m_f, m_b (kg per wheel)    [0.2, 100]        bicycle wheel to a heavy car's wheel + hub
    J_f, J_b (kg*m^2 / wheel)  [1e-3, 20]        (0.65 m R^2 default)
    body.m_car (kg)            [10, 5000]        eco-marathon prototype to heavy van
    body.m_driver (kg)         [0, 200]          0: no driver / ballast in m_car
    body.l_f, l_b (m)          [1e-3, 5]         CoG to shaft, wheelbase up to 10 m
    body.w (m)                 [0, 3]            CoG height above the shafts
    body.g (m/s^2)             [1, 30]           Moon 1.62 to Jupiter 24.8
    tyre.R (m)                 [0.1, 1]          kart 0.13 m to large truck wheels
    tyre.c1 (-)                [0.05, 2.5]       peak friction: ice to racing slicks
    tyre.c2 (-)                [0.1, 2]          shape factor C (> 2: mu changes sign)
    tyre.c3 (-)                [0.1, 100]        c1 c2 c3 = slip stiffness / load (10 default)
    tyre.c4 (-)                [-50, 1]          curvature E (Pacejka: E <= 1)
    tyre.v_eps (m/s)           [0.01, 10]        slip-denominator floor (a numerical choice)
    tyre.roll_scale (-)        [0, 10]           multiplier on mu_roll
    air.C (-), A (m^2)         [0, 2.5], [0, 20] drag coefficient, frontal area
    air.rho (kg/m^3)           [0, 5]            air density (1.2 at 20 C, sea level)
    air.v_wind (m/s)           [-50, 50]         head (> 0) or tail wind, up to a hurricane
    brakes.M_brake_max (N*m)   (0, 1e5]          total torque of four discs
    brakes.balance (-)         [0, 1]            front share
    powertrain.freewheel       true or false     overrunning clutch on the rear sprocket
    model.body, model.battery  one of the forms  (Model)
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import numbers
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np


class ParameterError(ValueError):
    """A car parameter (or parameter file) is invalid; the message names field, value and rule."""


@dataclass(frozen=True)
class Range:
    """Allowed values of a numeric field: lo <= value <= hi (lo itself excluded if lo_open).

    late: checked after the unit's whole-unit rule (the Pacejka curve check for c2, c4, whose
    message names the actual problem).
    """

    lo: float
    hi: float
    lo_open: bool = False
    why: str = ""
    late: bool = False

    def __str__(self) -> str:
        return f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}]"

    def __contains__(self, v) -> bool:
        return (v > self.lo if self.lo_open else v >= self.lo) and v <= self.hi

    def violated(self, v) -> str:
        """The condition v breaks, as the message says it: '> 0', '>= 0.5', '<= 50'."""
        if v > self.hi:
            return f"<= {self.hi:g}"
        if v <= 0 < self.lo or (v <= 0 and self.lo == 0 and self.lo_open):
            return "> 0"
        return f"{'>' if self.lo_open else '>='} {self.lo:g}"


#: knots of a table, at most, and the bound on |x|
TABLE_MAX_KNOTS = 10_000
TABLE_X_MAX = 1e8


def param_field(default, unit, source, rule: Range, doc=""):
    return field(default=default,
                 metadata={"unit": unit, "source": source, "rule": rule, "doc": doc})


_f = param_field     # short, for the tables below


def _choice(default, options, doc=""):
    return field(default=default, metadata={"unit": "-", "source": "derived", "rule": options,
                                            "doc": doc})


#: the options of a flag (a TOML boolean)
FLAG = (False, True)


def _flag(default, source, doc=""):
    """A flag added after the car's dict became a cache key: ``to_dict()`` leaves it out at its
    default, so every car without it keeps its params hash (the cached optima in agents)."""
    return field(default=default, metadata={"unit": "-", "source": source, "rule": FLAG,
                                            "doc": doc, "omit_default": True})


def _t(x, y, unit_x, unit_y, source, doc="", y_range=Range(0.0, 1e3)):
    return field(
        default_factory=lambda: Table(tuple(x), tuple(y)),
        metadata={"unit": f"{unit_y} vs {unit_x}", "source": source, "rule": "table", "doc": doc,
                  "y_range": y_range},
    )


# the ranges (see the module docstring for the reasons)
_OHM_MOTOR = Range(1e-4, 100.0, why="windings of a large to a small motor")
_OHM = Range(0.0, 10.0, why="0 for an ideal source or wiring")
_WHEEL_MASS = Range(0.2, 100.0, why="a bicycle wheel to a heavy car's wheel with hub and brake")
_WHEEL_J = Range(1e-3, 20.0, why="per wheel; about 0.65 m R^2")
_ARM = Range(1e-3, 5.0, why="CoG to a shaft")
_INDUCTANCE = Range(0.0, 1.0, lo_open=True, why="an inductance")


@dataclass(frozen=True)
class Table:
    """Piecewise-linear lookup table, clamped outside its x range."""

    x: tuple
    y: tuple

    def __call__(self, q):
        return np.interp(q, self.x, self.y)


_I_GRID = (10, 25, 50, 75, 104, 150, 200, 250, 300, 400, 500)
# past the paper's range the tables continue from the analytic forms of docs/parameters.md, so a car
# with a higher voltage or gear ratio stays on saturating flux and growing friction
_I_EXT = (600, 800, 1000, 1250, 1500, 2000)
_OMEGA_GRID = (0, 50, 100, 150, 200, 293.2, 400, 500, 600)
_OMEGA_EXT = (800, 1000, 1250, 1500, 2000)


def psi(I):
    """Flux linkage psi(I) = L_sr(I) I = 0.2355 tanh(I / 150) [Wb] (saturation, fitted at 104 A)."""
    return 0.2355 * np.tanh(np.asarray(I, float) / 150.0)


def dynamic_inductance_total(I):
    """L_s(I) + L_r(I) = 0.5e-3 (0.3 + 0.7 / cosh^2(I / 150)) [H], split 0.65 : 0.35."""
    return 0.5e-3 * (0.3 + 0.7 / np.cosh(np.asarray(I, float) / 150.0) ** 2)


def friction_torque_curve(omega):
    """M_res(omega) = 0.30 + 1.5e-3 omega + 3.7e-6 omega^2 [N*m] (1.06 N*m at 2800 rpm)."""
    omega = np.asarray(omega, float)
    return 0.30 + 1.5e-3 * omega + 3.7e-6 * omega ** 2


def _ext(values, x_ext, f, digits=6):
    return tuple(values) + tuple(float(f"{v:.{digits}g}") for v in f(np.array(x_ext, float)))


@dataclass(frozen=True)
class Motor:
    """Series wound DC motor DC/T4-48 (paper Table 1; equations X, XII)."""

    R_s: float = _f(0.023, "ohm", "derived", _OHM_MOTOR,
                    "stator winding resistance; split of 0.063 is an estimate")
    R_r: float = _f(0.040, "ohm", "derived", _OHM_MOTOR, "rotor winding resistance")
    J_r: float = _f(0.02, "kg*m^2", "estimate", Range(1e-5, 5.0, why="a small motor's rotor to a "
                    "large traction motor's"), "rotor inertia (~10 kg armature, r ~ 0.06 m)")
    L_sr: Table = _t(_I_GRID + _I_EXT, _ext(
        [1.568e-3, 1.556e-3, 1.514e-3, 1.451e-3, 1.359e-3, 1.196e-3, 1.024e-3, 0.877e-3, 0.757e-3,
         0.583e-3, 0.470e-3], _I_EXT, lambda I: psi(I) / I), "A", "H", "estimate",
        "mutual dynamic inductance; psi = 0.2355 tanh(I/150) Wb, 14.7 N*m at 104 A", _INDUCTANCE)
    L_s: Table = _t(_I_GRID + _I_EXT, _ext(
        [0.324e-3, 0.319e-3, 0.302e-3, 0.276e-3, 0.243e-3, 0.193e-3, 0.153e-3, 0.128e-3, 0.114e-3,
         0.102e-3, 0.099e-3], _I_EXT, lambda I: 0.65 * dynamic_inductance_total(I)), "A", "H",
        "estimate", "stator self dynamic inductance", _INDUCTANCE)
    L_r: Table = _t(_I_GRID + _I_EXT, _ext(
        [0.174e-3, 0.172e-3, 0.162e-3, 0.149e-3, 0.131e-3, 0.104e-3, 0.082e-3, 0.069e-3, 0.061e-3,
         0.055e-3, 0.053e-3], _I_EXT, lambda I: 0.35 * dynamic_inductance_total(I)), "A", "H",
        "estimate", "rotor self dynamic inductance", _INDUCTANCE)
    M_res: Table = _t(_OMEGA_GRID + _OMEGA_EXT, _ext(
        (0.30, 0.38, 0.49, 0.61, 0.75, 1.06, 1.49, 1.98, 2.53), _OMEGA_EXT,
        friction_torque_curve, 4),
        "rad/s", "N*m", "estimate", "bearing + brush friction on the rotor, 1.06 N*m at 2800 rpm",
        Range(0.0, 1e3, why="a friction torque"))


@dataclass(frozen=True)
class Battery:
    """Battery and wiring (equation XII). The supply voltage action is limited to V_batt."""

    V_batt: float = _f(50.9, "V", "estimate", Range(1.0, 1000.0, why="up to an 800 V EV pack"),
                       "EMF, 4 x 12 V AGM near full charge")
    R_batt: float = _f(0.040, "ohm", "estimate", _OHM, "internal resistance, 4 x ~10 mOhm")
    R_wire: float = _f(0.004, "ohm", "estimate", _OHM, "wires, contactor, fuse, lugs")


@dataclass(frozen=True)
class Powertrain:
    """Chain drive (equation XI, omega_b = omega_motor / i12)."""

    i12: float = _f(8.0, "-", "paper", Range(0.5, 50.0, why="z2/z1 of a real chain drive"),
                    "gear ratio z2/z1 (11/88)")
    eta: float = _f(0.96, "-", "estimate", Range(0.0, 1.0, lo_open=True, why="an efficiency"),
                    "single-stage roller chain efficiency")
    freewheel: bool = _flag(False, "estimate", "overrunning clutch on the rear sprocket: the "
                            "rotor decouples when the wheels overrun it (false: the paper's car, "
                            "rotor chained to the wheels)")


@dataclass(frozen=True)
class FrontWheels:
    """Freely rotating front wheels (equations I-III), per wheel."""

    m_f: float = _f(3.5, "kg", "estimate", _WHEEL_MASS, "mass per front wheel with rotating parts")
    J_f: float = _f(0.142, "kg*m^2", "estimate", _WHEEL_J, "inertia per front wheel, 0.65 m R^2")


@dataclass(frozen=True)
class RearWheels:
    """Driven back wheels with shaft, sprocket and discs (equations IV-VI), per wheel."""

    m_b: float = _f(5.0, "kg", "estimate", _WHEEL_MASS, "mass per rear wheel with rotating parts")
    J_b: float = _f(0.213, "kg*m^2", "estimate", _WHEEL_J,
                    "inertia per rear wheel, 0.65 m R^2 + 0.01")


@dataclass(frozen=True)
class Body:
    """Vehicle body incl. driver and stator (equations VII-IX)."""

    m_car: float = _f(176.2, "kg", "paper", Range(10.0, 5000.0, why="an eco-marathon prototype "
                      "to a heavy van"), "car mass without driver (all four wheels included)")
    m_driver: float = _f(75.0, "kg", "estimate", Range(0.0, 200.0, why="0: no driver"),
                         "driver mass")
    l_f: float = _f(0.95, "m", "estimate", _ARM, "CoG to front shaft")
    l_b: float = _f(0.75, "m", "estimate", _ARM, "CoG to back shaft")
    w: float = _f(0.30, "m", "estimate", Range(0.0, 3.0, why="CoG height above the shafts"),
                  "CoG height above the shafts' line")
    g: float = _f(9.81, "m/s^2", "paper", Range(1.0, 30.0, why="Moon 1.62 to Jupiter 24.8"),
                  "gravitational acceleration")


@dataclass(frozen=True)
class Tyre:
    """Pacejka tyre, slip and rolling resistance (section 3.2)."""

    R: float = _f(0.25, "m", "estimate", Range(0.1, 1.0, why="kart to large truck wheels"),
                  "effective wheel radius")
    c1: float = _f(0.9, "-", "paper", Range(0.05, 2.5, why="peak friction, ice to racing slicks"),
                   "Pacejka peak friction (stiffness coefficient in the paper)")
    c2: float = _f(1.4, "-", "paper", Range(0.1, 2.0, why="Pacejka's shape factor C; above 2 the "
                   "curve changes sign", late=True), "Pacejka shape coefficient")
    c3: float = _f(7.936, "-", "paper", Range(0.1, 100.0, why="c1 c2 c3 is the slip stiffness per "
                   "unit load, 10 by default"), "Pacejka coefficient (slip as a fraction)")
    c4: float = _f(-10.0, "-", "paper", Range(-50.0, 1.0, why="Pacejka's curvature factor E <= 1",
                   late=True), "Pacejka curvature coefficient")
    v_eps: float = _f(1.0, "m/s", "derived", Range(0.01, 10.0, why="a numerical floor"),
                      "low-speed floor of the slip denominator (README: study)")
    mu_roll: Table = _t((200, 400, 600, 800, 1000), (0.013, 0.014, 0.015, 0.016, 0.017), "N", "-",
                        "estimate", "rolling coefficient per wheel vs its normal load, 3 bar",
                        Range(0.0, 1.0, why="a rolling coefficient"))
    roll_scale: float = _f(1.0, "-", "derived", Range(0.0, 10.0, why="a multiplier on mu_roll"),
                           "multiplier on mu_roll (randomisation)")


@dataclass(frozen=True)
class Air:
    """Air resistance F_air = C A rho v_rel^2 / 2 (section 3.2)."""

    C: float = _f(0.5, "-", "estimate", Range(0.0, 2.5, why="a drag coefficient"),
                  "drag coefficient")
    A: float = _f(0.9, "m^2", "estimate", Range(0.0, 20.0, why="a frontal area"), "frontal area")
    rho: float = _f(1.20, "kg/m^3", "estimate", Range(0.0, 5.0, why="an air density"),
                    "air density at 20 C")
    v_wind: float = _f(0.0, "m/s", "estimate", Range(-50.0, 50.0, why="up to a hurricane"),
                       "head wind (> 0) or tail wind (< 0)")


@dataclass(frozen=True)
class Brakes:
    """Divided brake system with four discs; the braking torque action is split front/rear."""

    M_brake_max: float = _f(550.0, "N*m", "estimate", Range(0.0, 1e5, lo_open=True,
                            why="four discs of a heavy car"),
                            "total braking torque capacity (330 + 220)")
    balance: float = _f(0.6, "-", "estimate", Range(0.0, 1.0, why="a fraction"),
                        "front share of the braking torque")


@dataclass(frozen=True)
class Model:
    """Which form of two modelling choices the physics uses (docs/physics.md).

    body: "whole_car" is the car's moment balance (the body takes the chain couple and the brake
    reactions); "paper" is the paper's IX, where the body takes only L_sr I^2.
    battery: "buck" is the averaged buck chopper (the battery carries d I, d = V / V_batt);
    "paper" charges R_batt with the full motor current. ``CarParams.paper()`` selects both.
    """

    body: str = _choice("whole_car", ("whole_car", "paper"), "body moment balance")
    battery: str = _choice("buck", ("buck", "paper"), "battery behind the chopper")


UNITS = {
    "motor": Motor, "battery": Battery, "powertrain": Powertrain, "front_wheels": FrontWheels,
    "rear_wheels": RearWheels, "body": Body, "tyre": Tyre, "air": Air, "brakes": Brakes,
    "model": Model,
}


def _show(value) -> str:
    """repr of a value for a message, a huge integer shortened."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10 ** 20:
        return f"{str(value)[:8]}... ({len(str(abs(value)))} digits)"
    r = repr(value)
    return r if len(r) <= 200 else r[:200] + "..."


def check_scalar(path, value, meta, ranges=True):
    """The value as a float (or the chosen option); ranges=False checks type and finiteness."""
    unit, rule = meta["unit"], meta["rule"]
    if rule is FLAG:
        if not isinstance(value, (bool, np.bool_)):
            raise ParameterError(f"{path} = {_show(value)}: must be true or false (a flag; "
                                 f"allowed values: true, false)")
        return bool(value)
    if isinstance(rule, tuple):
        if not isinstance(value, str) or value not in rule:
            raise ParameterError(f"{path} = {_show(value)}: must be one of "
                                 f"{', '.join(map(repr, rule))}")
        return value
    allowed = f"allowed range {rule} {unit}" + (f" ({rule.why})" if rule.why else "")
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ParameterError(f"{path} = {_show(value)}: must be a number in {unit}; {allowed}")
    try:
        value = float(value)
    except (OverflowError, ValueError, TypeError):
        raise ParameterError(f"{path} = {_show(value)}: must be a finite number in {unit} (too "
                             f"large for a float); {allowed}") from None
    if not math.isfinite(value):
        raise ParameterError(f"{path} = {value} {unit}: must be finite; {allowed}")
    if ranges and value not in rule:
        raise ParameterError(f"{path} = {value} {unit}: must be {rule.violated(value)}; {allowed}")
    return value


def _list(a) -> str:
    """A table row for a message (long rows shortened)."""
    v = a.tolist()
    return repr(v) if len(v) <= 24 else repr(v[:20])[:-1] + f", ... ({len(v)} values)]"


def _floats(path, values, what):
    try:
        a = np.asarray(values, dtype=float)
    except (TypeError, ValueError, OverflowError) as e:
        raise ParameterError(f"{path}.{what} = {_show(values)}: must be numbers ({e})") from None
    return a


def _check_table(path, value, meta):
    if isinstance(value, dict):
        extra = set(value) - {"x", "y"}
        if extra or not {"x", "y"} <= set(value):
            raise ParameterError(f"{path}: a table needs exactly the keys 'x' and 'y', "
                                 f"got {sorted(value)}")
        try:
            value = Table(tuple(value["x"]), tuple(value["y"]))
        except TypeError:
            raise ParameterError(f"{path}: x and y must be lists of numbers, got "
                                 f"x = {value['x']!r}, y = {value['y']!r}") from None
    if not isinstance(value, Table):
        raise ParameterError(f"{path} = {value!r}: must be a Table(x, y) ({meta['unit']})")
    try:
        n_x, n_y = len(value.x), len(value.y)
    except TypeError:
        raise ParameterError(f"{path}: x and y must be sequences of numbers, got "
                             f"x = {value.x!r}, y = {value.y!r}") from None
    x = _floats(path, value.x, "x")
    y = _floats(path, value.y, "y")
    if x.ndim != 1 or y.ndim != 1:
        raise ParameterError(f"{path}: x and y must be flat sequences of numbers, got arrays of "
                             f"shape {x.shape} and {y.shape}")
    if len(x) != len(y):
        raise ParameterError(f"{path}: x has {n_x} values, y has {n_y}; "
                             "they must be equal in length")
    if len(x) < 2:   # the kernels interpolate between two knots (lookup.py)
        raise ParameterError(f"{path}: {len(x)} knot{'' if len(x) == 1 else 's'} (x = "
                             f"{_list(x)}, y = {_list(y)}); a table needs 2 to "
                             f"{TABLE_MAX_KNOTS} knots (a constant: two knots with the same y)")
    if len(x) > TABLE_MAX_KNOTS:
        raise ParameterError(f"{path}: {len(x)} knots; a table may have at most "
                             f"{TABLE_MAX_KNOTS}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ParameterError(f"{path}: tables must hold finite numbers, got x={_list(x)}, "
                             f"y={_list(y)}")
    if np.any(np.diff(x) <= 0):
        raise ParameterError(f"{path}.x = {_list(x)}: x values must be strictly increasing")
    if np.any(np.abs(x) > TABLE_X_MAX):
        raise ParameterError(f"{path}.x = {_list(x)}: x values must lie in "
                             f"[-{TABLE_X_MAX:g}, {TABLE_X_MAX:g}]")
    if np.any(y < 0):
        raise ParameterError(f"{path}.y = {_list(y)} ({meta['unit']}): values must be >= 0")
    if path.endswith(("L_sr", "L_s", "L_r")) and np.any(y <= 0):
        raise ParameterError(f"{path}.y = {_list(y)} ({meta['unit']}): inductances must be > 0")
    rng = meta.get("y_range")
    if rng is not None:
        bad = [float(v) for v in y if float(v) not in rng]
        if bad:
            raise ParameterError(f"{path}.y = {_list(y)} ({meta['unit']}): {bad[0]} is out of the "
                                 f"allowed range {rng}" + (f" ({rng.why})" if rng.why else ""))
    return Table(tuple(float(v) for v in x), tuple(float(v) for v in y))


def _validate_unit(name, obj):
    late = []
    for f in fields(obj):
        path = f"{name}.{f.name}"
        value = getattr(obj, f.name)
        rule = f.metadata["rule"]
        if rule == "table":
            value = _check_table(path, value, f.metadata)
        else:
            is_late = isinstance(rule, Range) and rule.late
            value = check_scalar(path, value, f.metadata, ranges=not is_late)
            if is_late:
                late.append((path, value, f.metadata))
        object.__setattr__(obj, f.name, value)
    if name == "tyre":
        _check_friction_curve(obj)
    for path, value, meta in late:
        check_scalar(path, value, meta)


def _check_friction_curve(t):
    """A friction curve opposes sliding: mu(s) > 0 for every slip s in (0, 1] (odd in s).

    Otherwise a sliding tyre pushes the way it slides and creates energy (c2 > 2 makes
    sin(c2 atan(...)) change sign; c4 > 1 can make the atan argument fall back below zero).
    """
    s = np.linspace(0.0, 1.0, 4001)[1:]
    b = t.c3 * s
    with np.errstate(all="ignore"):
        g = np.sin(t.c2 * np.arctan(b - t.c4 * (b - np.arctan(b))))
    bad = ~(np.isfinite(g) & (g > 0.0))
    if bad.any():
        s_bad = float(s[np.argmax(bad)])
        raise ParameterError(
            f"tyre.c2 = {t.c2}, tyre.c3 = {t.c3}, tyre.c4 = {t.c4}: the Pacejka curve "
            f"c1 sin(c2 atan(c3 s - c4 (c3 s - atan(c3 s)))) is not a friction curve: it is "
            f"<= 0 at slip s = {s_bad:.4g}; it must be > 0 for every slip in (0, 1] "
            "(e.g. 0 < c2 <= 2 and c4 <= 1)")


def _validating_init(init, name):
    # a __post_init__ attached after @dataclass is never called by the generated __init__,
    # so validation wraps __init__ itself (also covers dataclasses.replace)
    @functools.wraps(init)
    def __init__(self, *args, **kwargs):
        init(self, *args, **kwargs)
        _validate_unit(name, self)
    return __init__


for _name, _cls in UNITS.items():
    _cls.__init__ = _validating_init(_cls.__init__, _name)

_FIELD_UNIT = {f.name: unit for unit, cls in UNITS.items() for f in fields(cls)}
_SCALES = ("battery.V_batt", "motor.R_s", "motor.R_r", "battery.R_batt", "battery.R_wire",
           "body.m_car", "body.w", "tyre.c1")


def allowed_ranges() -> dict:
    """{"unit.name": (Range, unit)} of every numeric field (tables: the range of their y)."""
    out = {}
    for unit, cls in UNITS.items():
        for f in fields(cls):
            rule = f.metadata["rule"]
            if isinstance(rule, Range):
                out[f"{unit}.{f.name}"] = (rule, f.metadata["unit"])
            elif rule == "table":
                out[f"{unit}.{f.name}.y"] = (f.metadata["y_range"], f.metadata["unit"])
    return out


@dataclass(frozen=True)
class CarParams:
    """The whole car: one frozen dataclass per structural unit."""

    motor: Motor = field(default_factory=Motor)
    battery: Battery = field(default_factory=Battery)
    powertrain: Powertrain = field(default_factory=Powertrain)
    front_wheels: FrontWheels = field(default_factory=FrontWheels)
    rear_wheels: RearWheels = field(default_factory=RearWheels)
    body: Body = field(default_factory=Body)
    tyre: Tyre = field(default_factory=Tyre)
    air: Air = field(default_factory=Air)
    brakes: Brakes = field(default_factory=Brakes)
    model: Model = field(default_factory=Model)

    @classmethod
    def paper(cls, **changes) -> "CarParams":
        """The default car with the paper's own model forms (IX, R_batt on the full current)."""
        return cls().replace(body="paper", battery="paper", **changes)

    def __post_init__(self):
        for name, cls in UNITS.items():
            if not isinstance(getattr(self, name), cls):
                raise ParameterError(f"{name}: must be a {cls.__name__}, "
                                     f"got {getattr(self, name)!r}")
        try:
            self._check_whole_car()
        except ParameterError:
            raise
        except (ArithmeticError, ValueError) as e:    # overflow, division by zero, math domain
            raise ParameterError(f"this car's derived quantities cannot be computed "
                                 f"({type(e).__name__}: {e}); check {', '.join(_SCALES)}") from None

    # derived quantities -------------------------------------------------------------------
    @property
    def m0(self) -> float:
        """Body mass incl. driver and stator, without the four wheels [kg] (derived)."""
        b = self.body
        return b.m_car + b.m_driver - 2 * self.front_wheels.m_f - 2 * self.rear_wheels.m_b

    @property
    def m_total(self) -> float:
        return self.body.m_car + self.body.m_driver

    def static_normal_loads(self):
        """(N_f, N_b) on the shafts at rest [N] (equations VIII, IX with a_s = 0, I = 0)."""
        b = self.body
        l = b.l_f + b.l_b
        N_b = self.m0 * b.g * b.l_f / l
        return self.m0 * b.g - N_b, N_b

    def _check_whole_car(self):
        if self.m0 <= 0:
            raise ParameterError(
                f"body.m_car = {self.body.m_car} kg with m_driver = {self.body.m_driver} kg leaves "
                f"m0 = {self.m0:.3f} kg for the body after the wheels (2 front_wheels.m_f + "
                f"2 rear_wheels.m_b = {self.m_total - self.m0:g} kg): must be > 0")
        # a wheel's rotating parts lie within its tyre radius: J <= m R^2 (a ring at R)
        R = self.tyre.R
        for unit, m_name, J_name in (("front_wheels", "m_f", "J_f"), ("rear_wheels", "m_b", "J_b")):
            m, J = getattr(getattr(self, unit), m_name), getattr(getattr(self, unit), J_name)
            if J > m * R * R:
                raise ParameterError(
                    f"{unit}.{J_name} = {J:g} kg*m^2 with {unit}.{m_name} = {m:g} kg and tyre.R = "
                    f"{R:g} m: a wheel's inertia is at most m R^2 = {m * R * R:.4g} kg*m^2 (all of "
                    "its mass at the tyre radius; the default is 0.65 m R^2)")
        # with l_f, l_b > 0 no wheel is unloaded at rest; a lift in motion is a PhysicsError
        b = self.body
        # the algebraic loop (a_s, N_b) is solvable only if load transfer stays below this bound
        transfer = 2.0 * self.tyre.c1 * self.m0 * b.w / (b.l_f + b.l_b)
        if transfer >= self.m_total:
            raise ParameterError(
                f"body.w = {b.w} m: CoG too high for the wheelbase body.l_f + body.l_b = "
                f"{b.l_f + b.l_b:g} m with tyre.c1 = {self.tyre.c1:g} (2 c1 m0 w / (l_f + l_b) = "
                f"{transfer:.1f} kg must be < m_total = body.m_car + body.m_driver = "
                f"{self.m_total:.1f} kg)")
        I_max = self.max_current()
        for name in ("L_sr", "L_s", "L_r"):
            x_end = getattr(self.motor, name).x[-1]
            if x_end < I_max:
                raise ParameterError(
                    f"motor.{name}.x ends at {x_end:g} A, but this car's current can reach "
                    f"{I_max:.1f} A (battery.V_batt = {self.battery.V_batt:g} V over the circuit's "
                    f"resistance, motor.R_s + motor.R_r + battery.R_wire = "
                    f"{self.motor.R_s + self.motor.R_r + self.battery.R_wire:g} ohm with "
                    f"battery.R_batt = {self.battery.R_batt:g} ohm): the table must cover "
                    f"[0, {I_max:.1f}] A (the default tables "
                    "come from psi(I) = 0.2355 tanh(I/150) Wb, see params.psi)")

    def max_current(self) -> float:
        """Largest current the chopper can drive [A] (stall, omega = 0, best duty d).

        L dI/dt > 0 needs I < d V_batt / (d^2 R_batt + R_m) ("buck") or V / (R_batt + R_m)
        ("paper"); the buck bound peaks at d = sqrt(R_m / R_batt) when R_m < R_batt.
        """
        V, R_b = self.battery.V_batt, self.battery.R_batt
        R_m = self.motor.R_s + self.motor.R_r + self.battery.R_wire
        try:
            if self.model.battery == "buck" and R_m < R_b:
                I = V / (2.0 * math.sqrt(R_m * R_b))
            else:
                I = V / (R_b + R_m)
        except ArithmeticError as e:
            I, err = math.inf, e
        else:
            err = None
        if not math.isfinite(I):
            raise ParameterError(
                f"battery.V_batt = {V:g} V over motor.R_s + motor.R_r + battery.R_wire = {R_m:g} "
                f"ohm and battery.R_batt = {R_b:g} ohm: the largest current is not finite"
                + (f" ({type(err).__name__}: {err})" if err else ""))
        return I

    # editing, files ------------------------------------------------------------------------
    def replace(self, **changes) -> "CarParams":
        """A copy with some values changed: ``replace(i12=6)`` or ``replace(**{"body.w": 0.3})``."""
        per_unit: dict[str, dict] = {}
        for key, value in changes.items():
            if "." in key:
                unit, name = key.split(".", 1)
            else:
                unit, name = _FIELD_UNIT.get(key), key
            if unit not in UNITS or name not in {f.name for f in fields(UNITS[unit])}:
                raise ParameterError(_unknown(key, list(_FIELD_UNIT)))
            per_unit.setdefault(unit, {})[name] = value
        new = {u: dataclasses.replace(getattr(self, u), **c) for u, c in per_unit.items()}
        return dataclasses.replace(self, **new)

    def to_dict(self) -> dict:
        """{unit: {field: value}}, tables as {"x": [...], "y": [...]}; a flag at its default is
        left out (see _flag: the dict's hash identifies cached results)."""
        out = {}
        for unit in UNITS:
            obj = getattr(self, unit)
            out[unit] = {}
            for f in fields(obj):
                v = getattr(obj, f.name)
                if f.metadata.get("omit_default") and v == f.default:
                    continue
                out[unit][f.name] = {"x": list(v.x), "y": list(v.y)} if isinstance(v, Table) else v
        return out

    @classmethod
    def from_dict(cls, data: dict, *, where: str = "parameters") -> "CarParams":
        if not isinstance(data, dict):
            raise ParameterError(f"{where}: expected a table of structural units, "
                                 f"got {type(data).__name__}")
        units = {}
        for unit, values in data.items():
            if unit not in UNITS:
                raise ParameterError(f"{where}: " + _unknown(unit, list(UNITS)))
            if not isinstance(values, dict):
                raise ParameterError(f"{where}: [{unit}] must be a table, got {values!r}")
            names = [f.name for f in fields(UNITS[unit])]
            for k in values:
                if k not in names:
                    raise ParameterError(f"{where}: [{unit}] " + _unknown(k, names))
            units[unit] = UNITS[unit](**values)
        return cls(**units)

    @classmethod
    def from_toml(cls, path) -> "CarParams":
        """Load a car from TOML; keys missing from the file keep their defaults.

        Any subset of the keys is a car: a file of a few overrides (``data/cars/freewheel.toml``)
        or a written file with keys taken out. A cut-off file is refused where it can be told:
        a file that starts with the line ``to_toml`` writes first (``TOML_HEADER``) is that
        writer's output, which always holds every key, in one order, and ends with a newline;
        it is refused as cut off (a truncated copy or download) if it does not end with a
        newline, or if its keys are only the writer's first ones (a cut after a line end).
        A hand-written file cut inside a number (``M_brake_max = 5`` from 500) is a valid,
        complete-looking file and cannot be told apart.
        """
        path = Path(path)
        try:
            text = path.read_text()
        except FileNotFoundError:
            raise ParameterError(f"{path}: parameter file not found") from None
        except (OSError, UnicodeDecodeError) as e:
            raise ParameterError(f"{path}: cannot read the parameter file ({e})") from None
        written = text.startswith(TOML_HEADER) or (len(text) >= 9 and TOML_HEADER.startswith(text))
        if written:
            _check_not_cut(path, text)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ParameterError(f"{path}: not valid TOML ({e})") from None
        if written:
            _check_all_keys(path, data)
        return cls.from_dict(data, where=str(path))

    def to_toml(self, path) -> None:
        Path(path).write_text(self.to_toml_string())

    def to_toml_string(self) -> str:
        lines = [TOML_HEADER]
        tables = []
        for unit, values in self.to_dict().items():
            lines.append(f"\n[{unit}]")
            for f in fields(UNITS[unit]):
                v = values.get(f.name, getattr(getattr(self, unit), f.name))
                if isinstance(v, dict):
                    tables.append((f"{unit}.{f.name}", v, f.metadata))
                elif isinstance(v, bool):
                    lines.append(f"{f.name} = {'true' if v else 'false'}  # true or false, "
                                 f"{f.metadata['source']}")
                elif isinstance(v, str):
                    lines.append(f'{f.name} = "{v}"  # one of {", ".join(f.metadata["rule"])}')
                else:
                    lines.append(f"{f.name} = {v!r}  # {f.metadata['unit']}, {f.metadata['source']}"
                                 f", allowed {f.metadata['rule']}")
        for name, v, meta in tables:
            lines.append(f"\n[{name}]  # {meta['unit']}, {meta['source']}")
            lines.append(f"x = {[float(a) for a in v['x']]!r}")
            lines.append(f"y = {[float(a) for a in v['y']]!r}")
        return "\n".join(lines) + "\n"


#: the first line of every file ``CarParams.to_toml`` writes (``from_toml`` knows its files by it)
TOML_HEADER = "# mvm-env car parameters (SI units); see PARAMETERS.md for provenance"
_CUT = "the file looks cut off (a truncated copy or download?)"


@functools.cache
def _writer_keys() -> tuple:
    """The keys ``to_toml`` writes, in the order of its lines (unit.field, then every table's
    .x and .y), read off the writer's own output so that the two cannot drift apart."""
    keys, section = [], None
    for line in CarParams().to_toml_string().splitlines():
        if line.startswith("["):
            section = line[1:line.index("]")]
        elif section and " = " in line:
            keys.append(f"{section}.{line.split(' = ', 1)[0]}")
    return tuple(keys)


def _check_not_cut(path, text: str) -> None:
    """A file of the writer's ends with a newline (see ``CarParams.from_toml``)."""
    if text.endswith("\n"):
        return
    if "\n" not in text:
        raise ParameterError(f"{path}: only the beginning of the first line CarParams.to_toml "
                             f"writes ({text!r}); {_CUT}")
    last = text.rsplit("\n", 1)[1]
    raise ParameterError(f"{path}: does not end with a newline, as every file CarParams.to_toml "
                         f"writes does (its first line says it wrote this one): the last line "
                         f"{_show(last)} may be cut short; {_CUT}. Write it again (a file of "
                         "your own: end it with a newline, or drop the first line)")


def _check_all_keys(path, data: dict) -> None:
    """A file of the writer's holds every key; the writer's first k keys only is a cut."""
    have = set()
    for unit, values in data.items():
        for key, v in (values.items() if isinstance(values, dict) else ()):
            have.update((f"{unit}.{key}.{c}" for c in v) if isinstance(v, dict)
                        else (f"{unit}.{key}",))
    order = _writer_keys()
    k = len(have)
    if k < len(order) and have == set(order[:k]):
        after = "has none of its keys" if k == 0 else f"ends after {order[k - 1]}"
        raise ParameterError(f"{path}: {after} and lacks {order[k]} and the {len(order) - k - 1} "
                             "keys after it, which CarParams.to_toml always writes (its first "
                             f"line says it wrote this file); {_CUT}. Write it again (a file of "
                             "a few overrides: drop the first line)")


#: cars shipped with the package, by name (``load_car``): "default" is ``CarParams()``; the
#: others are TOML files in mvm_env/data/cars/<name>.toml (keys missing keep the defaults)
BUILTIN_CARS = ("default", "freewheel")
_CAR_DIR = Path(__file__).resolve().parent / "data" / "cars"


def builtin_car_path(name: str) -> Path:
    """The TOML file of a shipped car (not "default", which has none)."""
    if name not in BUILTIN_CARS or name == "default":
        raise ParameterError(f"car = {name!r}: no shipped car file (shipped cars: "
                             f"{', '.join(BUILTIN_CARS)})")
    return _CAR_DIR / f"{name}.toml"


def load_car(car=None) -> "CarParams":
    """A car from what a config or a command line gives: None or "default" (the default car),
    a CarParams, the name of a shipped car (``BUILTIN_CARS``, e.g. "freewheel": the default car
    with a freewheel) or the path of a TOML car file. A name wins over a file of that name in
    the working folder (as for tracks); give "./freewheel" for the file."""
    if car is None:
        return CarParams()
    if isinstance(car, CarParams):
        return car
    if isinstance(car, str) and car in BUILTIN_CARS:
        return CarParams() if car == "default" else CarParams.from_toml(builtin_car_path(car))
    if isinstance(car, (str, Path)):
        if not Path(car).exists() and "/" not in str(car) and not str(car).endswith(".toml"):
            close = difflib.get_close_matches(str(car), BUILTIN_CARS, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ParameterError(f"car = {car!r}: neither a shipped car{hint} (shipped: "
                                 f"{', '.join(BUILTIN_CARS)}) nor a TOML car file")
        return CarParams.from_toml(car)
    raise ParameterError(f"car = {car!r}: must be a CarParams, the name of a shipped car "
                         f"({', '.join(BUILTIN_CARS)}), a path to a TOML car file, or None "
                         "(the default car)")


def _unknown(key, valid):
    close = difflib.get_close_matches(key, valid, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"unknown key {key!r}{hint} (valid: {', '.join(valid)})"


def describe(unit_cls) -> list[tuple[str, float, str, str, str]]:
    """(name, default, unit, source, doc) rows of a structural unit, for docs and reports."""
    rows = []
    for f in fields(unit_cls):
        d = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        rows.append((f.name, d, f.metadata["unit"], f.metadata["source"], f.metadata["doc"]))
    return rows
