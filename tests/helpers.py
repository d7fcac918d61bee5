"""Helpers shared by test modules (pytest puts this folder on sys.path)."""

from __future__ import annotations

import numpy as np

from deltaftc.analysis.metrics import episode_metrics


def assert_same_episode(a, b) -> None:
    """Two EpisodeResults agree: every series bit for bit (NaN = NaN), qpos, events, metrics."""
    assert a.status == b.status and a.reason == b.reason
    assert np.array_equal(a.t, b.t)
    assert a.series.keys() == b.series.keys()
    for k in a.series:
        assert np.array_equal(a.series[k], b.series[k], equal_nan=True), k
    assert np.array_equal(a.qpos, b.qpos, equal_nan=True)
    assert a.t_detect == b.t_detect
    assert a.alarms == b.alarms and a.events == b.events
    assert a.isolated_channels == b.isolated_channels and a.faulty_channels == b.faulty_channels
    assert a.max_constraint_violation == b.max_constraint_violation and a.max_tilt == b.max_tilt
    ma, mb = episode_metrics(a), episode_metrics(b)
    assert ma.keys() == mb.keys()
    for k in ma:
        va, vb = ma[k], mb[k]
        if isinstance(va, float) and isinstance(vb, float) and np.isnan(va):
            assert np.isnan(vb), k
        else:
            assert va == vb, k
