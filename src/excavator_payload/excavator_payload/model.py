"""The identified payload model: what `identify` writes and every weigher loads.

A ROS 2 parameter file (`/**: ros__parameters: payload_model: ...`), so a
node starts with `--params-file MACHINE.yaml --params-file PARAMS.yaml`.
It holds the decoupled model's π (dynamics.PARAM_NAMES), the cylinder
friction (friction.FRICTION_NAMES) with their standard errors, the held
friction at rest, the posterior covariance of all of them (priors included,
ALL_NAMES order), the residual noise model (noise.py), the paper's static fit
(Table 1), the bucket CoG polar coordinates (eq. 22–23), the derivative
filter, fit quality (with each parameter's provenance: data, prior or both)
the rod speeds the identification saw (speed_range: beyond them the friction
curve is extrapolated, and the weighing trusts those samples less) and
provenance of the bags.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from excavator_payload import __version__
from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.dynamics import PARAM_NAMES
from excavator_payload.errors import UserError
from excavator_payload.friction import FRICTION_NAMES, FrictionShape
from excavator_payload.noise import N_FEATURES, NoiseModel
from excavator_payload.yamlio import flatten, load_parameter_file, unflatten, write_parameter_file

ROOT = 'payload_model'
FORMAT_VERSION = 2
STATIC_NAMES = ('pi_s1', 'pi_s2', 'pi_s3', 'pi_s4', 'pi_s5', 'pi_s6')
HELD_NAMES = ('f_boom_held', 'f_stick_held', 'f_bucket_held')
ALL_NAMES: tuple[str, ...] = PARAM_NAMES + FRICTION_NAMES + HELD_NAMES
"""Every fitted parameter: the rows and columns of `PayloadModel.covariance`."""


class ModelError(UserError, ValueError):
    """A parameter file that cannot serve as a payload model; one line naming the key."""


@dataclass(frozen=True)
class PayloadModel:
    """Identified parameters of one machine (SI units)."""

    machine_name: str
    pi: np.ndarray
    pi_std: np.ndarray
    friction: np.ndarray
    friction_std: np.ndarray
    rest_friction: np.ndarray
    static_pi_s: np.ndarray
    r4: float
    alpha4: float
    friction_shape: FrictionShape = FrictionShape()
    filter: SavitzkyGolay = SavitzkyGolay()
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((len(ALL_NAMES),) * 2))
    noise: NoiseModel = field(default_factory=lambda: NoiseModel.constant(np.full(3, 300.0)))
    speed_range: np.ndarray = field(default_factory=lambda: np.full(3, 10.0))
    quality: Mapping[str, Any] = field(default_factory=dict)
    provenance: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(ALL_NAMES)
        cov = np.asarray(self.covariance, dtype=float)
        if cov.shape != (n, n):
            raise ValueError(f'covariance: expected {n}x{n}, got {cov.shape}')
        object.__setattr__(self, 'covariance', 0.5 * (cov + cov.T))

    @property
    def theta(self) -> np.ndarray:
        """Every fitted parameter in ALL_NAMES order: π, friction, held friction."""
        return np.concatenate([self.pi, self.friction, self.rest_friction])

    @property
    def load_point(self) -> tuple[float, float]:
        """The paper's load position: the empty bucket's CoG (r4, α4) in the bucket frame."""
        return (self.r4 * np.cos(self.alpha4), self.r4 * np.sin(self.alpha4))

    def to_parameters(self) -> dict[str, Any]:
        """The nested `ros__parameters` content."""
        return {ROOT: {
            'format_version': FORMAT_VERSION,
            'machine_name': self.machine_name,
            'parameter_names': list(PARAM_NAMES),
            'parameters': _floats(self.pi),
            'std_errors': _floats(self.pi_std),
            'friction_names': list(FRICTION_NAMES),
            'friction': _floats(self.friction),
            'friction_std_errors': _floats(self.friction_std),
            'friction_shape': {'v_eps': float(self.friction_shape.v_eps),
                               'v_stribeck': float(self.friction_shape.v_stribeck)},
            'rest_friction': _floats(self.rest_friction),
            'speed_range': _floats(self.speed_range),
            'covariance': _floats(self.covariance),
            'noise': {'coefficients': _floats(self.noise.coefficients),
                      'correlation_s': _floats(self.noise.correlation_s),
                      'v_hold': float(self.noise.v_hold), 'form': _floats(self.noise.form)},
            'static_parameters': _floats(self.static_pi_s),
            'bucket_cog': {'r4': float(self.r4), 'alpha4': float(self.alpha4)},
            'filter': {'rate_hz': float(self.filter.rate_hz),
                       'window_s': float(self.filter.window_s), 'order': int(self.filter.order)},
            'quality': dict(self.quality),
            'provenance': dict(self.provenance) | {'software_version': __version__},
        }}

    def save(self, path: str | Path) -> None:
        write_parameter_file(path, self.to_parameters())


def _positive(section: Section, values: np.ndarray, key: str) -> np.ndarray:
    if np.any(values <= 0):
        raise section.error(key, 'must be positive')
    return values


def _floats(a: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(a, dtype=float).ravel()]


class Section:
    """One root key of a parameter file (nested or rclpy-flat), read with one-line errors naming
    the key."""

    def __init__(self, params: Mapping[str, Any], root: str, source: str, hint: str) -> None:
        try:
            tree = unflatten(flatten(params)) if any('.' in str(k) for k in params) else params
        except ValueError as exc:
            raise ModelError(f'{source}: {exc}') from None
        if root not in tree:
            raise ModelError(f'{source}: {root}: missing ({hint})')
        if not isinstance(tree[root], Mapping):
            raise ModelError(f'{source}: {root}: must be a mapping')
        self.node, self.root, self.source = tree[root], root, source

    def error(self, key: str, reason: str) -> ModelError:
        return ModelError(f'{self.source}: {self.root}.{key}: {reason}')

    def get(self, key: str, kind: type | tuple[type, ...]) -> Any:
        node: Any = self.node
        for part in key.split('.'):
            if not isinstance(node, Mapping) or part not in node:
                raise self.error(key, 'missing')
            node = node[part]
        if kind is float and isinstance(node, int) and not isinstance(node, bool):
            node = float(node)
        if not isinstance(node, kind) or isinstance(node, bool):
            raise self.error(key, f'wrong type {type(node).__name__}')
        return node

    def mapping(self, key: str) -> dict[str, Any]:
        """An optional free-form mapping (quality, provenance)."""
        node = self.node.get(key, {}) or {}
        if not isinstance(node, Mapping):
            raise self.error(key, f'must be a mapping, got {type(node).__name__}')
        return dict(node)


def model_from_parameters(params: Mapping[str, Any], source: str = 'parameters') -> PayloadModel:
    """Parse the nested or rclpy-flat parameters into a PayloadModel; ModelError names the key."""
    section = Section(params, ROOT, source, 'not a parameter file written by identify')
    get = section.get

    def vector(key: str, n: int) -> np.ndarray:
        raw = get(key, (list, tuple))
        try:
            arr = np.asarray(raw, dtype=float)
        except (TypeError, ValueError):
            raise section.error(key, 'must be a list of numbers') from None
        if arr.shape != (n,):
            raise section.error(key, f'must hold {n} numbers, got {arr.size}')
        if not np.all(np.isfinite(arr)):
            raise section.error(key, 'must be finite')
        return arr

    version = get('format_version', int)
    if version != FORMAT_VERSION:
        raise section.error('format_version',
                            f'{version} is not supported (expected {FORMAT_VERSION}: run '
                            f'identify again)')
    names = tuple(get('parameter_names', (list, tuple)))
    if names != PARAM_NAMES:
        raise section.error('parameter_names',
                            f'do not match this version ({", ".join(PARAM_NAMES)})')
    if tuple(get('friction_names', (list, tuple))) != FRICTION_NAMES:
        raise section.error('friction_names', 'do not match this version')
    shape = FrictionShape(v_eps=get('friction_shape.v_eps', float),
                          v_stribeck=get('friction_shape.v_stribeck', float))
    n_all = len(ALL_NAMES)
    cov = vector('covariance', n_all * n_all).reshape(n_all, n_all)
    if (np.any(np.diag(cov) < 0)
        or not np.allclose(cov, cov.T, rtol=1e-6, atol=1e-9 * np.abs(cov).max())):
        raise section.error('covariance', 'must be a symmetric covariance matrix')
    noise_parts = {key: vector(f'noise.{key}', n) for key, n in
                   (('coefficients', 3 * N_FEATURES), ('correlation_s', 3), ('form', 9))}
    for key, values in noise_parts.items():
        if np.any(values < 0):
            raise section.error(f'noise.{key}', 'must be non-negative')
    noise = NoiseModel(noise_parts['coefficients'], noise_parts['correlation_s'],
                       float(_positive(section, np.array([get('noise.v_hold', float)]),
                                       'noise.v_hold')[0]),
                       noise_parts['form'])
    filt = SavitzkyGolay(rate_hz=get('filter.rate_hz', float),
                         window_s=get('filter.window_s', float), order=get('filter.order', int))
    if not (shape.v_eps > 0 and shape.v_stribeck > 0 and filt.rate_hz > 0 and filt.window_s > 0
            and 1 <= filt.order <= 5):
        raise section.error('filter/friction_shape', 'values out of range')
    return PayloadModel(
        machine_name=get('machine_name', str),
        pi=vector('parameters', len(PARAM_NAMES)),
        pi_std=vector('std_errors', len(PARAM_NAMES)),
        friction=vector('friction', len(FRICTION_NAMES)),
        friction_std=vector('friction_std_errors', len(FRICTION_NAMES)),
        rest_friction=vector('rest_friction', 3),
        speed_range=_positive(section, vector('speed_range', 3), 'speed_range'),
        static_pi_s=vector('static_parameters', len(STATIC_NAMES)),
        r4=get('bucket_cog.r4', float),
        alpha4=get('bucket_cog.alpha4', float),
        friction_shape=shape,
        filter=filt,
        covariance=cov,
        noise=noise,
        quality=section.mapping('quality'),
        provenance=section.mapping('provenance'),
    )


def load_model(path: str | Path, machine_name: str | None = None) -> PayloadModel:
    """Read PARAMS.yaml; with machine_name, refuse a file identified on another machine."""
    model = model_from_parameters(load_parameter_file(path), source=str(path))
    if machine_name is not None and model.machine_name != machine_name:
        raise ModelError(f'{path}: {ROOT}.machine_name: identified on "{model.machine_name}", '
                         f'not on this machine "{machine_name}"')
    return model
