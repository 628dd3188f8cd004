"""`LeanExecutor.ticking`: a node whose inputs wake nothing is polled once per tick, and the
executor sleeps in between (it does not spin for work)."""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import pytest
import rclpy
from rclpy.context import Context

from excavator_payload.live.processes import private_domain
from excavator_payload.nodes.common import LeanExecutor

pytestmark = pytest.mark.dds


@dataclass
class _Mux:
    polls: list[float] = field(default_factory=list)

    def poll(self) -> None:
        self.polls.append(time.monotonic())


@dataclass
class _Node:
    tick_s: float
    mux: _Mux = field(default_factory=_Mux)


def test_a_ticking_node_is_polled_once_per_tick() -> None:
    context = Context()
    rclpy.init(context=context, domain_id=private_domain(97))
    try:
        source = _Node(0.02)
        executor = LeanExecutor(context=context, ticking=[source])  # type: ignore[list-item]
        spins = 0
        start = time.monotonic()
        while time.monotonic() - start < 1.0:
            executor.spin_once()
            spins += 1
        executor.shutdown(timeout_sec=0.1)
    finally:
        rclpy.try_shutdown(context=context)
    ticks = source.mux.polls
    assert 20 <= len(ticks) <= 51, len(ticks)  # 50 at 20 ms; fewer only on a loaded machine
    gaps = [b - a for a, b in zip(ticks, ticks[1:])]
    assert min(gaps) >= 0.015, 'never two polls within one tick'
    assert spins <= 3 * len(ticks) + 30, f'{spins} spins for {len(ticks)} ticks: the executor spins'
