"""Tests of excavator_payload.priors: the physics the fit falls back on where the bags say nothing.

The relations must hold, within their stated 1σ, for arms the suite was not shaped on: the
simulator's nominal arm and arms of other proportions (its arm_seed), on every shipped machine.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from excavator_payload.dynamics import PARAM_NAMES, parameters_from_links
from excavator_payload.machine import load_machine
from excavator_payload.model import ALL_NAMES
from excavator_payload.priors import arm_prior
from excavator_payload.simulation.truth import geometry, true_links

CONFIG = Path(__file__).resolve().parents[1] / 'config'
MACHINES = sorted(p.name for p in CONFIG.glob('*.yaml'))


@pytest.mark.parametrize('name', MACHINES)
@pytest.mark.parametrize('arm_seed', [None, 801, 1401, 2001, 3601, 7])
def test_the_relations_hold_for_arms_of_other_proportions(name, arm_seed):
    machine = load_machine(CONFIG / name)
    true = parameters_from_links(geometry(machine), *true_links(machine, arm_seed))
    prior = arm_prior(machine, PARAM_NAMES, dict(zip(PARAM_NAMES, true)))
    z = (prior.a @ true - prior.b) / prior.sigma
    relations = [k for k, label in enumerate(prior.labels) if 'broad' not in label]
    assert len(relations) == 6
    assert np.all(np.abs(z[relations]) < 3.0), dict(zip(np.array(prior.labels)[relations], z[relations]))


def test_every_parameter_has_a_proper_prior():
    machine = load_machine(CONFIG / 'machine.yaml')
    true = parameters_from_links(geometry(machine), *true_links(machine))
    prior = arm_prior(machine, ALL_NAMES, dict(zip(PARAM_NAMES, true)))
    assert prior.names == ALL_NAMES
    assert np.linalg.matrix_rank(prior.information()) == len(ALL_NAMES)
    # a subset of names gets only the rows it can hold
    sub = arm_prior(machine, ('pi_s1', 'pi_s2'), dict(zip(PARAM_NAMES, true)))
    assert sub.a.shape[1] == 2 and all(np.count_nonzero(row) == 1 for row in sub.a)


def test_slew_terms_are_never_zero():
    """(m3 + m4)·a2² alone makes the boom's π_w5 tens of thousands of kg·m²: the prior says so."""
    machine = load_machine(CONFIG / 'machine.yaml')
    true = parameters_from_links(geometry(machine), *true_links(machine))
    prior = arm_prior(machine, PARAM_NAMES, dict(zip(PARAM_NAMES, true)))
    w5 = PARAM_NAMES.index('pi_w5')
    d3 = PARAM_NAMES.index('pi_d3')
    row = next(k for k, label in enumerate(prior.labels) if label == 'boom slender')
    assert prior.a[row, d3] == 1.0 and prior.a[row, w5] == -1.0
    assert 0.0 < prior.b[row] < 0.05 * true[d3] and prior.sigma[row] < 0.02 * true[d3]
