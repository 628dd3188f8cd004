"""The simulator: a machine as hard on the estimator as a real one, writing contract bags.

Each bag `DIR` (a rosbag2 directory, mcap) comes with its ground truth in
`DIR.truth.json`, beside the directory (`bags/static_empty` →
`bags/static_empty.truth.json`); `truth_path(bag)` names it, `load_truth(bag)`
reads it. The JSON object holds:

- `machine`, `scenario`, `seed`, `payload_kg`, `options` (duration, pitch,
  roll [rad], friction_scale, noise_scale, back_pressure [Pa]), `time_origin`
  and `duration` [s];
- `payload`: `t` (absolute log times, 10 Hz) and `mass_kg`, the load in the bucket;
- `lifts`: per bucketful (cycles) `start`, `end` (absolute log times [s]: from
  the bucket leaving the dig to the start of the dump) and `mass_kg`;
- `rests`: the rest poses (`start`, `end`, `theta` [rad], `approach` per joint ±1);
- `load_cog` (x, z) in the bucket frame [m] and its `load_cog_offset` from the
  empty bucket's CoG;
- `links`: the true `mass`, `com`, `inertia` (about the CoG) of boom, stick, bucket,
  and `parameters`: π (`dynamics.PARAM_NAMES` → value) from them;
- `friction`: per cylinder coulomb, static [N], viscous [N·s/m] and shape;
- `sensors`: noise levels, resolutions, per IMU position, yaw offset and biases;
- `pressure_range_mpa`: the true chamber pressures' range.

Modules: `truth` (true arm, friction), `trajectories`, `friction`, `sensors`,
`scenarios`, `simulator` (simulate, write), `command` (the `simulate` verb),
`reference` (`make bags`).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def truth_path(bag: str | Path) -> Path:
    """The ground-truth file of a simulated bag: `<bag>.truth.json` beside the bag directory."""
    bag = Path(bag)
    return bag.with_name(bag.name.rstrip('/') + '.truth.json')


def load_truth(bag: str | Path) -> dict[str, Any]:
    """The ground truth of a simulated bag (see the package docstring)."""
    path = truth_path(bag)
    truth = json.loads(path.read_text())
    if not isinstance(truth, dict):
        raise ValueError(f'{path}: ground truth is not a JSON object')
    return truth
