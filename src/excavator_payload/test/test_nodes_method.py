"""The payload estimator's `method` parameter switches the weighing method live (issue 6)."""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rosbags.highlevel import AnyReader

from excavator_payload.bags import TYPESTORE
from excavator_payload.live.processes import executable, private_domain
from excavator_payload.nodes.diagnostics import key_values
from excavator_payload.nodes.payload_estimator import PROCESS_S

from test_nodes_pipeline import CYCLES, MACHINE, InProcess

pytestmark = [pytest.mark.dds, pytest.mark.slow]


@pytest.fixture(scope='module')
def analytical_lifts(params_yaml: Path) -> list[dict]:
    """The analytical method's lifts of the cycles bag, offline (`estimate --json`)."""
    r = subprocess.run([executable('excavator-payload'), 'estimate', '--machine', str(MACHINE), '--params',
                        str(params_yaml), str(CYCLES), '--json', '--quiet'], capture_output=True, text=True,
                       check=True, timeout=300)
    return json.loads(r.stdout)['bags'][0]['analytical']['lifts']


def _messages(bag: Path) -> list[tuple[str, bytes, float]]:
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        return [(c.topic, bytes(raw), t * 1e-9) for c, t, raw in reader.messages()]


def test_method_switch_live(params_yaml: Path, analytical_lifts: list[dict]) -> None:
    nodes = InProcess(params_yaml, private_domain(71))
    try:
        est = nodes.estimator
        assert est.method == 'least_squares'
        refused = est.set_parameters([Parameter('method', value='quadratic')])[0]
        assert not refused.successful and 'least_squares' in refused.reason
        messages = _messages(CYCLES)
        switch_at = messages[0][2] + 20.0
        before = [m for m in messages if m[2] < switch_at]
        after = [m for m in messages if m[2] >= switch_at]
        for topic, raw, t in before:
            nodes.feed(topic, raw, t)
        n_before = len(nodes.masses)
        per_block = round(PROCESS_S * 200.0)  # one mass per processed block
        assert n_before > 1000 / per_block and len(nodes.lifts) <= 1  # the first lift may still await its tare
        assert est.set_parameters([Parameter('method', value='analytical')])[0].successful
        assert key_values(est.health.status())['method'] == 'analytical'
        for topic, raw, t in after:
            nodes.feed(topic, raw, t)
        assert len(nodes.masses) - n_before > 5000 / per_block, 'the estimate goes on after the switch'
        assert np.all(np.isfinite(nodes.masses))
        later = [l['mass_kg'] for l in analytical_lifts if l['start'] >= switch_at]
        # the least-squares lift before the switch (its tare cut short by the switch), then the analytical ones
        assert len(nodes.lifts) == 1 + len(later), (nodes.lifts, later)
        np.testing.assert_allclose(nodes.lifts[1:], later, rtol=0.01)
    finally:
        nodes.close()
