"""The machine description (contract section 3): frozen dataclasses, loading, validation.

The schema is the contract's `machine` tree exactly, with three relaxations:

- `gravity` is optional (default 9.80665 m/s²);
- `linkage` is required only when the bucket cylinder's `rod_link` or the bucket
  IMU's `link` is `rocker`, and optional otherwise;
- an optional `limits: {boom: [lo, hi], stick: [lo, hi], bucket: [lo, hi]}`
  gives the working ranges of θ2, θ3, θ4 [rad] over which the geometry is
  checked; each defaults to the contract's range (θ2 -45…55°, θ3 -155…-35°,
  θ4 -140…+35°).

Numbers may be written as ints (`750`) where floats are meant; bools are not
numbers. Every failure is a MachineError whose message is one line naming the
full key path (`machine.cylinders.stick.rod: must be smaller than bore ...`).
Beyond types and signs, the geometry is checked over the working range: the
four-bar closes everywhere and no cylinder's pins coincide. A Machine built by
hand is taken as is; load_machine and machine_from_parameters validate.
"""
from __future__ import annotations

import array
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import cylinders as _cyl
from . import kinematics as _kin
from .errors import one_line
from .yamlio import flatten, load_parameter_file, unflatten

DEFAULT_GRAVITY = 9.80665
LINKS = ('cabin', 'boom', 'stick', 'bucket', 'rocker')
CYLINDER_PAIRS: Mapping[str, tuple[str, tuple[str, ...]]] = {
    'boom': ('cabin', ('boom',)),
    'stick': ('boom', ('stick',)),
    'bucket': ('stick', ('rocker', 'bucket')),
}
IMU_LINKS: Mapping[str, tuple[str, ...]] = {
    'cabin': ('cabin',), 'boom': ('boom',), 'stick': ('stick',), 'bucket': ('bucket', 'rocker'),
}
JOINT_SYMBOLS = {'boom': 'θ2', 'stick': 'θ3', 'bucket': 'θ4'}
CHECK_GRID = 721
MIN_CYLINDER_LENGTH = 1e-3


class MachineError(ValueError):
    """An invalid machine description; the message is one line naming the full key path."""

    def __init__(self, key: str, reason: str, source: str | None = None) -> None:
        self.key = key
        self.reason = one_line(reason)
        self.source = source
        prefix = f'{source}: ' if source else ''
        super().__init__(f'{prefix}{key}: {self.reason}')

    def __reduce__(self) -> tuple[type[MachineError], tuple[str, str, str | None]]:
        return (type(self), (self.key, self.reason, self.source))


@dataclass(frozen=True)
class Cylinder:
    """A hydraulic cylinder between two links; base and rod_end are [x, z] pins in those links'
    frames [m]."""

    name: str
    base_link: str
    base: tuple[float, float]
    rod_link: str
    rod_end: tuple[float, float]
    bore: float
    rod: float

    @property
    def area_cap(self) -> float:
        """Cap-side piston area π·bore²/4 [m²]."""
        return math.pi * self.bore ** 2 / 4.0

    @property
    def area_rod(self) -> float:
        """Rod-side (annulus) area π·(bore² - rod²)/4 [m²]."""
        return math.pi * (self.bore ** 2 - self.rod ** 2) / 4.0


@dataclass(frozen=True)
class Linkage:
    """The bucket four-bar P-M-L-J4: pivot P in the stick frame, link pin L in the bucket frame,
    branch ±1."""

    rocker_pivot: tuple[float, float]
    rocker_length: float
    link_length: float
    bucket_pin: tuple[float, float]
    branch: int


@dataclass(frozen=True)
class Imu:
    """Where an IMU sits: its link and the angle of its x axis from the link's x axis [rad,
    CCW]."""

    link: str
    mount_angle: float


def _deg_range(lo: float, hi: float) -> tuple[float, float]:
    return (math.radians(lo), math.radians(hi))


@dataclass(frozen=True)
class JointLimits:
    """Working ranges (lo, hi) of θ2, θ3, θ4 [rad], over which the geometry is checked."""

    boom: tuple[float, float] = _deg_range(-45.0, 55.0)
    stick: tuple[float, float] = _deg_range(-155.0, -35.0)
    bucket: tuple[float, float] = _deg_range(-140.0, 35.0)

    def grid(self, n: int = CHECK_GRID) -> np.ndarray:
        """Joint angles (n, 3) spanning each range from lo to hi."""
        return np.stack([np.linspace(lo, hi, n)
                         for lo, hi in (self.boom, self.stick, self.bucket)], axis=-1)


@dataclass(frozen=True)
class Machine:
    """The machine description of contract section 3, SI units; a2, a3, a4 are the paper's link
    lengths."""

    name: str
    gravity: float
    slew_offset: float
    boom_length: float
    stick_length: float
    bucket_length: float
    bucket_mass_empty: float
    pressure_scale: float
    cylinders: Mapping[str, Cylinder]
    linkage: Linkage | None
    imus: Mapping[str, Imu]
    limits: JointLimits = field(default_factory=JointLimits)

    @property
    def a2(self) -> float:
        """Boom length, foot pin to stick pin [m]."""
        return self.boom_length

    @property
    def a3(self) -> float:
        """Stick length, stick pin to bucket pin [m]."""
        return self.stick_length

    @property
    def a4(self) -> float:
        """Bucket length, bucket pin to tip [m]."""
        return self.bucket_length

    def to_parameters(self) -> dict[str, Any]:
        """The nested parameters {'machine': {...}}, as write_parameter_file takes them and
        load_machine reads them."""
        tree: dict[str, Any] = {
            'name': self.name,
            'gravity': self.gravity,
            'slew_offset': self.slew_offset,
            'boom': {'length': self.boom_length},
            'stick': {'length': self.stick_length},
            'bucket': {'length': self.bucket_length, 'mass_empty': self.bucket_mass_empty},
            'pressure_scale': self.pressure_scale,
            'cylinders': {
                name: {'base_link': c.base_link, 'base': list(c.base), 'rod_link': c.rod_link,
                       'rod_end': list(c.rod_end), 'bore': c.bore, 'rod': c.rod}
                for name, c in self.cylinders.items()
            },
        }
        if self.linkage is not None:
            lk = self.linkage
            tree['linkage'] = {'rocker_pivot': list(lk.rocker_pivot),
                               'rocker_length': lk.rocker_length, 'link_length': lk.link_length,
                               'bucket_pin': list(lk.bucket_pin), 'branch': lk.branch}
        tree['imus'] = {name: {'link': imu.link, 'mount_angle': imu.mount_angle}
                        for name, imu in self.imus.items()}
        tree['limits'] = {'boom': list(self.limits.boom), 'stick': list(self.limits.stick),
                          'bucket': list(self.limits.bucket)}
        return {'machine': tree}


# --- parsing ------------------------------------------------------------------------

def _describe(value: Any) -> str:
    if value is None:
        return 'null'
    if isinstance(value, (bool, np.bool_)):
        return f'bool {bool(value)}'
    if isinstance(value, str):
        return f'string {value!r}'
    if isinstance(value, Mapping):
        return 'a mapping'
    if isinstance(value, (Sequence, array.array, np.ndarray)):
        return f'a list of {len(value)}'
    return f'{type(value).__name__} {value!r}'


def _section(value: Any, key: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise MachineError(key, f'must be a mapping, got {_describe(value)}')
    return value


def _keys(section: Mapping[str, Any], key: str, required: tuple[str, ...],
          optional: tuple[str, ...] = ()) -> None:
    allowed = required + optional
    for name in section:
        if name not in allowed:
            raise MachineError(f'{key}.{name}',
                               f'unknown key (expected one of: {", ".join(allowed)})')
    for name in required:
        if name not in section:
            raise MachineError(f'{key}.{name}', 'missing')


def _is_number(value: Any) -> bool:
    return (isinstance(value, (int, float, np.integer, np.floating))
            and not isinstance(value, (bool, np.bool_)))


def _number(value: Any, key: str) -> float:
    if not _is_number(value):
        raise MachineError(key, f'must be a number, got {_describe(value)}')
    x = float(value)
    if not math.isfinite(x):
        raise MachineError(key, f'must be finite, got {x}')
    return x


def _positive(value: Any, key: str) -> float:
    x = _number(value, key)
    if x <= 0.0:
        raise MachineError(key, f'must be positive, got {x:g}')
    return x


def _pair(value: Any, key: str) -> tuple[float, float]:
    if (isinstance(value, (str, bytes, Mapping))
        or not isinstance(value, (Sequence, array.array, np.ndarray))):
        raise MachineError(key, f'must be a list of 2 numbers, got {_describe(value)}')
    if len(value) != 2:
        raise MachineError(key, f'must be a list of 2 numbers, got {_describe(value)}')
    return (_number(value[0], f'{key}[0]'), _number(value[1], f'{key}[1]'))


def _string(value: Any, key: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise MachineError(key, f'must be a non-empty string, got {_describe(value)}')
    return value


def _link(value: Any, key: str, allowed: tuple[str, ...]) -> str:
    name = _string(value, key)
    if name not in LINKS:
        raise MachineError(key, f'unknown link {name!r} (links: {", ".join(LINKS)})')
    if name not in allowed:
        raise MachineError(key, f'must be {" or ".join(repr(a) for a in allowed)}, got {name!r}')
    return name


def _cylinder(name: str, value: Any, key: str) -> Cylinder:
    sec = _section(value, key)
    _keys(sec, key, ('base_link', 'base', 'rod_link', 'rod_end', 'bore', 'rod'))
    parent, children = CYLINDER_PAIRS[name]
    pair = f'the {name} cylinder joins {parent} to {" or ".join(children)}'
    base_link = _string(sec['base_link'], f'{key}.base_link')
    rod_link = _string(sec['rod_link'], f'{key}.rod_link')
    for sub, link, allowed in (('base_link', base_link, (parent,)),
                               ('rod_link', rod_link, children)):
        if link not in LINKS:
            raise MachineError(f'{key}.{sub}',
                               f'unknown link {link!r} (links: {", ".join(LINKS)})')
        if link not in allowed:
            raise MachineError(f'{key}.{sub}',
                               f'must be {" or ".join(repr(a) for a in allowed)} '
                               f'({pair}), got {link!r}')
    bore = _positive(sec['bore'], f'{key}.bore')
    rod = _positive(sec['rod'], f'{key}.rod')
    if rod >= bore:
        raise MachineError(f'{key}.rod', f'must be smaller than bore ({bore:g} m), got {rod:g}')
    return Cylinder(name=name, base_link=base_link, base=_pair(sec['base'], f'{key}.base'),
                    rod_link=rod_link, rod_end=_pair(sec['rod_end'], f'{key}.rod_end'),
                    bore=bore, rod=rod)


def _linkage(value: Any, key: str) -> Linkage:
    sec = _section(value, key)
    _keys(sec, key, ('rocker_pivot', 'rocker_length', 'link_length', 'bucket_pin', 'branch'))
    branch = sec['branch']
    if not _is_number(branch) or float(branch) not in (1.0, -1.0):
        shown = f'{float(branch):g}' if _is_number(branch) else _describe(branch)
        raise MachineError(f'{key}.branch', f'must be 1 or -1, got {shown}')
    bucket_pin = _pair(sec['bucket_pin'], f'{key}.bucket_pin')
    if math.hypot(*bucket_pin) < MIN_CYLINDER_LENGTH:
        raise MachineError(f'{key}.bucket_pin',
                           'must not coincide with the bucket pin (0, 0) of the bucket frame')
    return Linkage(rocker_pivot=_pair(sec['rocker_pivot'], f'{key}.rocker_pivot'),
                   rocker_length=_positive(sec['rocker_length'], f'{key}.rocker_length'),
                   link_length=_positive(sec['link_length'], f'{key}.link_length'),
                   bucket_pin=bucket_pin, branch=int(branch))


def _limits(value: Any, key: str) -> JointLimits:
    sec = _section(value, key)
    _keys(sec, key, (), ('boom', 'stick', 'bucket'))
    default = JointLimits()
    ranges: dict[str, tuple[float, float]] = {}
    for joint in ('boom', 'stick', 'bucket'):
        if joint not in sec:
            ranges[joint] = getattr(default, joint)
            continue
        lo, hi = _pair(sec[joint], f'{key}.{joint}')
        if lo >= hi:
            raise MachineError(f'{key}.{joint}',
                               f'lower limit must be below the upper one, got [{lo:g}, {hi:g}]')
        if lo < -math.pi or hi > math.pi:
            raise MachineError(f'{key}.{joint}',
                               f'must lie within [-π, π] rad, got [{lo:g}, {hi:g}]')
        ranges[joint] = (lo, hi)
    return JointLimits(**ranges)


def _length_section(value: Any, key: str, extra: tuple[str, ...] = ()) -> Mapping[str, Any]:
    sec = _section(value, key)
    _keys(sec, key, ('length',) + extra)
    return sec


def _parse(value: Any, key: str = 'machine') -> Machine:
    sec = _section(value, key)
    _keys(sec, key,
          ('name', 'slew_offset', 'boom', 'stick', 'bucket', 'pressure_scale', 'cylinders',
           'imus'),
          ('gravity', 'linkage', 'limits'))
    boom = _length_section(sec['boom'], f'{key}.boom')
    stick = _length_section(sec['stick'], f'{key}.stick')
    bucket = _length_section(sec['bucket'], f'{key}.bucket', ('mass_empty',))
    cyl_sec = _section(sec['cylinders'], f'{key}.cylinders')
    _keys(cyl_sec, f'{key}.cylinders', tuple(CYLINDER_PAIRS))
    cylinders = {n: _cylinder(n, cyl_sec[n], f'{key}.cylinders.{n}') for n in CYLINDER_PAIRS}
    imu_sec = _section(sec['imus'], f'{key}.imus')
    _keys(imu_sec, f'{key}.imus', tuple(IMU_LINKS))
    imus: dict[str, Imu] = {}
    for n, allowed in IMU_LINKS.items():
        k = f'{key}.imus.{n}'
        s = _section(imu_sec[n], k)
        _keys(s, k, ('link', 'mount_angle'))
        imus[n] = Imu(link=_link(s['link'], f'{k}.link', allowed),
                      mount_angle=_number(s['mount_angle'], f'{k}.mount_angle'))
    linkage = _linkage(sec['linkage'], f'{key}.linkage') if 'linkage' in sec else None
    if linkage is None:
        if cylinders['bucket'].rod_link == 'rocker':
            raise MachineError(f'{key}.linkage',
                               "missing (required: the bucket cylinder's rod_link is 'rocker')")
        if imus['bucket'].link == 'rocker':
            raise MachineError(f'{key}.linkage',
                               "missing (required: the bucket IMU's link is 'rocker')")
    machine = Machine(
        name=_string(sec['name'], f'{key}.name'),
        gravity=_positive(sec['gravity'], f'{key}.gravity') if 'gravity' in sec
        else DEFAULT_GRAVITY, slew_offset=_number(sec['slew_offset'], f'{key}.slew_offset'),
        boom_length=_positive(boom['length'], f'{key}.boom.length'),
        stick_length=_positive(stick['length'], f'{key}.stick.length'),
        bucket_length=_positive(bucket['length'], f'{key}.bucket.length'),
        bucket_mass_empty=_positive(bucket['mass_empty'], f'{key}.bucket.mass_empty'),
        pressure_scale=_positive(sec['pressure_scale'], f'{key}.pressure_scale'),
        cylinders=cylinders,
        linkage=linkage,
        imus=imus,
        limits=_limits(sec['limits'], f'{key}.limits') if 'limits' in sec else JointLimits(),
    )
    _check_geometry(machine, key)
    return machine


# --- geometry over the working range ------------------------------------------------

def _check_geometry(machine: Machine, key: str) -> None:
    """The four-bar closes on a grid of θ4 over the bucket limits, and no cylinder's pins meet."""
    grid = machine.limits.grid()
    theta_r = None
    if machine.linkage is not None:
        theta_r = _kin.rocker_angle_from_bucket(machine.linkage, machine.a3, grid[:, 2])
        bad = np.isnan(theta_r)
        if bad.any():
            lo, hi = machine.limits.bucket
            raise MachineError(f'{key}.linkage',
                               f'cannot close for θ4 in [{grid[bad, 2].min():.3f}, '
                               f'{grid[bad, 2].max():.3f}] rad (working range {key}.limits.bucket '
                               f'[{lo:.3f}, {hi:.3f}])')
    for j, name in enumerate(_cyl.CYLINDERS):
        geometry = _cyl.pin_geometry(machine, name)
        symbol = JOINT_SYMBOLS[name]
        if geometry.on_rocker:
            assert theta_r is not None
            angles, symbol = np.unwrap(theta_r), 'θr'
        else:
            angles = grid[:, j]
        closest = _closest_angle(geometry, float(angles.min()), float(angles.max()))
        if closest is not None:
            angles = np.append(angles, closest)
        lengths = _cyl.cylinder_length(geometry, angles)
        k = int(np.argmin(lengths))
        if lengths[k] < MIN_CYLINDER_LENGTH:
            raise MachineError(f'{key}.cylinders.{name}',
                               f'base and rod_end pins coincide (length {lengths[k]:.2g} m) '
                               f'at {symbol} = {_kin.wrap_angle(angles[k]):.4f} rad, within the '
                               f'working range')


def _closest_angle(geometry: _cyl.PinGeometry, lo: float, hi: float) -> float | None:
    """The angle in [lo, hi] at which the rod end passes closest to the base, if the arc reaches
    it."""
    to_base = geometry.base - geometry.pivot
    if math.hypot(*to_base) == 0.0 or math.hypot(*geometry.rod_end) == 0.0:
        return None
    best = math.atan2(to_base[1], to_base[0]) - math.atan2(geometry.rod_end[1],
                                                           geometry.rod_end[0])
    best += 2.0 * math.pi * math.ceil((lo - best) / (2.0 * math.pi))
    return best if best <= hi else None


# --- entry points -------------------------------------------------------------------

def machine_from_parameters(params: Mapping[str, Any]) -> Machine:
    """The Machine from a ros__parameters mapping, nested or with rclpy's dotted names; other keys
    are ignored."""
    try:
        tree = unflatten(flatten(params))
    except ValueError as exc:
        raise MachineError('machine', str(exc)) from None
    if 'machine' not in tree:
        raise MachineError('machine', 'missing (the parameters hold no machine tree)')
    return _parse(tree['machine'])


def load_machine(path: str | os.PathLike[str]) -> Machine:
    """The Machine of a ROS 2 parameter file (its `/**` entry); ParameterFileError or MachineError
    otherwise."""
    params = load_parameter_file(path)
    try:
        return machine_from_parameters(params)
    except MachineError as exc:
        raise MachineError(exc.key, exc.reason, source=os.fspath(path)) from None
