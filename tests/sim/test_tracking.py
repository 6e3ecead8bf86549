"""The tracking-error model: each effect alone against its parameter, on hand-built scenes."""

from __future__ import annotations

import numpy as np
import pytest

from bevtraj.data.schema import Scene
from bevtraj.sim.tracking import TrackingErrorModel, in_view, perceive

T = 200


def lanes_scene(n: int = 20, speed: float = 5.0, gap_m: float = 4.0, name: str = "lanes") -> Scene:
    """The ego (last row) drives +x at ``speed``; agent i drives beside it at y = (i+1) * gap_m (m)."""
    t = np.arange(T) * 0.1
    pos = np.zeros((n + 1, T, 2))
    for i in range(n):
        pos[i, :, 0] = 3.0 * i - 20.0 + speed * t
        pos[i, :, 1] = (i + 1) * gap_m
    pos[n, :, 0] = speed * t
    return Scene(
        name=name,
        source="memory",
        timestamps=t,
        agent_ids=(*[f"a{i}" for i in range(n)], "ego"),
        agent_types=np.zeros(n + 1, dtype=np.int64),
        sizes=np.tile([4.0, 1.8, 1.5], (n + 1, 1)),
        positions=pos,
        headings=np.zeros((n + 1, T)),
        valid=np.ones((n + 1, T), bool),
        ego_index=n,
        keyframe=np.ones(T, bool),
    )


def rows_by_id(scene: Scene) -> dict[str, int]:
    return {aid: i for i, aid in enumerate(scene.agent_ids)}


def test_perfect_tracking_reports_the_truth_in_view() -> None:
    truth = lanes_scene(n=15)  # agent i at y = 4 (i + 1): a12 .. a14 beyond 51.2 m, never in view
    out = perceive(truth, TrackingErrorModel.perfect())
    rows = rows_by_id(out)
    assert "ego" in rows and not any(k.startswith("false:") for k in rows)
    e = rows["ego"]
    np.testing.assert_array_equal(out.positions[e], truth.positions[truth.ego_index])
    view = in_view(truth, 51.2)
    for i, aid in enumerate(truth.agent_ids[:-1]):
        if not view[i].any():
            assert f"trk:{aid}" not in rows
            continue
        r = rows[f"trk:{aid}"]
        np.testing.assert_array_equal(out.valid[r], view[i])
        np.testing.assert_array_equal(out.positions[r][view[i]], truth.positions[i][view[i]])
    assert "trk:a11" in rows and "trk:a12" not in rows  # y = 48 m is inside, 52 m outside


def test_noise_misses_and_late_starts_match_their_parameters() -> None:
    truth = lanes_scene(n=10, gap_m=2.0)  # everyone in view at every step
    model = TrackingErrorModel.perfect().with_updates(position_sigma_m=0.5, heading_sigma_rad=0.1)
    out = perceive(truth, model)
    errors, heading_errors = [], []
    for i, aid in enumerate(truth.agent_ids[:-1]):
        r = rows_by_id(out)[f"trk:{aid}"]
        errors.append(out.positions[r] - truth.positions[i])
        heading_errors.append(out.headings[r] - truth.headings[i])
    err = np.concatenate(errors).reshape(-1)
    assert abs(err.std() / 0.5 - 1) < 0.05 and abs(err.mean()) < 0.03  # independent: 4,000 samples
    assert abs(np.concatenate(heading_errors).std() / 0.1 - 1) < 0.06

    smooth = perceive(truth, model.with_updates(noise_correlation=0.9))
    e = np.stack(
        [
            smooth.positions[rows_by_id(smooth)[f"trk:a{i}"], :, 0] - truth.positions[i, :, 0]
            for i in range(10)
        ]
    )
    lag1 = np.mean(e[:, 1:] * e[:, :-1]) / np.mean(e * e)
    assert abs(e.std() / 0.5 - 1) < 0.15 and abs(lag1 - 0.9) < 0.03  # AR(1): std sigma, lag-1 rho

    missing = perceive(truth, TrackingErrorModel.perfect().with_updates(miss_prob=0.2))
    reported = np.array([missing.valid[rows_by_id(missing)[f"trk:{a}"]] for a in truth.agent_ids[:-1]])
    assert abs((~reported).mean() - 0.2) < 0.03

    late = perceive(truth, TrackingErrorModel.perfect().with_updates(max_start_delay_steps=7))
    starts = [int(np.argmax(late.valid[rows_by_id(late)[f"trk:{a}"]])) for a in truth.agent_ids[:-1]]
    assert min(starts) >= 0 and max(starts) <= 7 and len(set(starts)) > 1
    for a, s in zip(truth.agent_ids[:-1], starts, strict=True):
        assert late.valid[rows_by_id(late)[f"trk:{a}"], s:].all()  # no misses: contiguous after the start


def test_identity_switches_swap_close_pairs_only() -> None:
    truth = lanes_scene(n=2, gap_m=1.0)  # a0 at y = 1, a1 at y = 2: always 1 m apart (+3 m in x)
    pos = truth.positions.copy()
    pos[1, :100, 1] = 30.0  # a1 far away for the first 10 s, alongside a0 from step 100 on
    truth = Scene(**{**truth.__dict__, "positions": pos})
    model = TrackingErrorModel.perfect().with_updates(id_switch_prob=0.5, id_switch_radius_m=4.0)
    out = perceive(truth, model)
    r0 = rows_by_id(out)["trk:a0"]
    on_a0 = np.all(out.positions[r0] == truth.positions[0], axis=1)
    on_a1 = np.all(out.positions[r0] == truth.positions[1], axis=1)
    assert (on_a0 | on_a1).all()  # a track always follows one real agent
    assert on_a0[:100].all() and on_a1[100:].any()  # no switch while apart, some once close
    none = perceive(truth, TrackingErrorModel.perfect().with_updates(id_switch_radius_m=4.0))
    assert np.array_equal(none.positions[rows_by_id(none)["trk:a0"]], truth.positions[0])


def test_false_tracks_rate_length_and_field_of_view() -> None:
    truth = lanes_scene(n=1)
    model = TrackingErrorModel.perfect().with_updates(false_tracks_per_step=0.5, false_track_mean_steps=6.0)
    out = perceive(truth, model)
    fp = [i for i, a in enumerate(out.agent_ids) if a.startswith("false:")]
    assert abs(len(fp) / (0.5 * T) - 1) < 0.2  # Poisson: 100 expected, std 10
    lengths = out.valid[fp].sum(axis=1)
    assert abs(lengths[out.valid[fp, -1] == 0].mean() / 6.0 - 1) < 0.25
    view = in_view(out, 51.2)
    starts = np.argmax(out.valid[fp], axis=1)
    assert view[fp, starts].all()  # born inside the field of view
    for r, s in zip(fp, starts, strict=True):
        steps = np.flatnonzero(out.valid[r])
        assert np.array_equal(steps, np.arange(s, s + len(steps)))  # one contiguous run
        if len(steps) > 2:
            speed = np.linalg.norm(np.diff(out.positions[r, steps], axis=0), axis=1) / 0.1
            assert np.allclose(speed, speed[0]) and speed[0] <= 3.0 + 1e-9


def test_determinism_and_bad_parameters() -> None:
    truth = lanes_scene(n=6)
    a, b = perceive(truth, TrackingErrorModel()), perceive(truth, TrackingErrorModel())
    assert a.agent_ids == b.agent_ids and np.array_equal(a.positions, b.positions)
    c = perceive(truth, TrackingErrorModel(seed=1))
    assert a.agent_ids != c.agent_ids or not np.array_equal(a.positions, c.positions)
    other = perceive(lanes_scene(n=6, name="other"), TrackingErrorModel())
    assert not np.array_equal(a.positions[: len(other.positions)], other.positions[: len(a.positions)])
    for bad, match in (
        ({"miss_prob": 1.0}, "miss_prob"),
        ({"position_sigma_m": -1.0}, "position_sigma_m"),
        ({"max_start_delay_steps": 1.5}, "max_start_delay_steps"),
        ({"false_track_mean_steps": 0.5}, "false_track_mean_steps"),
        ({"range_m": float("nan")}, "range_m"),
    ):
        with pytest.raises(ValueError, match=match):
            TrackingErrorModel(**bad)  # type: ignore[arg-type]
