"""The batched twin reproduces single twins bit for bit (mujoco rollout_test style)."""

from __future__ import annotations

import numpy as np
import pytest
from srm.twin.batch import BatchTwin
from srm.twin.params import load_params
from srm.twin.twin import Twin


def test_batch_matches_single_twins_bit_for_bit():
    seeds = [3, 4, 5]
    rng = np.random.default_rng(0)
    commands = rng.uniform(-2.5, 2.5, (40, len(seeds)))
    batch = BatchTwin(seeds=seeds, nthread=2)
    got = np.array([np.stack(batch.step(c)) for c in commands])  # (T, 2, nsim)
    z_batch = batch.z_true()
    for i, seed in enumerate(seeds):
        twin = Twin(seed=seed)
        ref = np.array([[m.x1, m.x2] for m in (twin.step(a) for a in commands[:, i])])
        assert np.array_equal(got[:, :, i], ref)
        assert z_batch[i] == twin.truth().z_true
        assert batch.truth_x1()[i] == twin.truth().x1


def test_batch_with_different_parameters_matches_single_twins():
    base = load_params()
    plist = [
        base,
        base.replace(material={"youngs_modulus": 4.0e5}, hysteresis={"stiffness_ratio": 0.3}),
    ]
    commands = np.linspace(-2, 2, 30)
    batch = BatchTwin(plist, seeds=[0, 0], nthread=2)
    got = np.array([batch.step(np.array([a, a]))[0] for a in commands])
    for i, p in enumerate(plist):
        twin = Twin(p, seed=0)
        ref = np.array([twin.step(a).x1 for a in commands])
        assert np.array_equal(got[:, i], ref)
    assert not np.array_equal(got[:, 0], got[:, 1])


def test_a_diverging_simulation_in_a_batch_raises_and_names_it(tmp_path, monkeypatch):
    from srm.twin.twin import SimulationDiverged

    monkeypatch.chdir(tmp_path)  # MuJoCo logs the warning to ./MUJOCO_LOG.TXT
    batch = BatchTwin(seeds=[0, 1, 2], nthread=2)
    batch.step(np.zeros(3))
    batch.qvel[1, 0] = 1e12  # MuJoCo resets it to rest and counts a warning
    with pytest.raises(SimulationDiverged, match=r"simulation\(s\) \[1\] diverged"):
        batch.step(np.zeros(3))
