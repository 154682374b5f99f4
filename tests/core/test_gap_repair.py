"""Offline gap repair: each candidate filler on the motion it is exact on, self-validation choosing
the right one, observed samples untouched, and a physical take where the repair beats the baselines."""

import numpy as np
import pytest

from ropemocap_addon.core.tracker.api import INVENTED, OBSERVED
from ropemocap_addon.core.tracker.offline import fillers
from ropemocap_addon.core.tracker.offline import gap_repair as gr
from ropemocap_addon.core.tracker.state import RopeArrays


def _gap_samples(n_frames, j, start, stop):
    """Flat sample arrays (kk, jj, a, b) of trace j missing at frames start..stop-1."""
    kk = np.arange(start, stop)
    return kk, np.full(len(kk), j), np.full(len(kk), start - 1), np.full(len(kk), stop)


def _arrays(pos, missing):
    """RopeArrays holding pos (F, R, 3), INVENTED where missing (F, R) (positions there garbage)."""
    f, r, _ = pos.shape
    arr = RopeArrays(f, r, 1)
    arr.pos[:] = pos
    arr.status[:] = np.where(missing, INVENTED, OBSERVED)
    arr.pos[missing] = 1e4  # whatever the online pass left: the repair must not read it
    return arr


def test_spline_exact_on_a_cubic_path():
    t = np.arange(60, dtype=np.float64)
    path = np.stack([0.01 * t ** 3 - 0.5 * t ** 2 + 3 * t, -0.002 * t ** 3 + t, 0.3 * t ** 2], axis=1)
    pos = path[:, None, :].astype(np.float32).astype(np.float64)
    obs = np.ones((60, 1), bool)
    kk, jj, a, b = _gap_samples(60, 0, 20, 45)
    obs[kk, 0] = False
    est = fillers.spline(pos, obs, kk, jj, a, b)
    np.testing.assert_allclose(est, pos[kk, 0], atol=1e-6 * np.abs(pos).max())


def test_spline_weights_match_scipy_not_a_knot():
    from scipy.interpolate import CubicSpline

    knots = np.array([-3, -2, -1, 0, 17, 18, 19, 20], dtype=np.float64)
    y = np.random.default_rng(3).normal(size=8)
    q = np.arange(1, 17, dtype=np.float64)
    np.testing.assert_allclose(fillers.spline_weights(knots, q) @ y, CubicSpline(knots, y)(q), atol=1e-12)


def test_hermite_exact_on_a_quadratic_path_and_linear_on_a_line():
    t = np.arange(40, dtype=np.float64)
    quad = np.stack([0.2 * t ** 2 - t, 3 * t, -0.05 * t ** 2], axis=1)[:, None, :]
    obs = np.ones((40, 1), bool)
    kk, jj, a, b = _gap_samples(40, 0, 10, 30)
    obs[kk, 0] = False
    np.testing.assert_allclose(fillers.hermite(quad, obs, kk, jj, a, b), quad[kk, 0], atol=1e-9)
    line = np.stack([2 * t, -t, 0 * t + 5], axis=1)[:, None, :]
    np.testing.assert_allclose(fillers.linear(line, kk, jj, a, b), line[kk, 0], atol=1e-9)


def test_pattern_and_neighbours_motion_exact_on_rigid_motion_with_the_neighbours():
    rng = np.random.default_rng(0)
    f, r = 80, 5
    wobble = np.cumsum(rng.normal(size=(f, 3)) * 20.0, axis=0)  # rough common motion: no spline follows it
    rest = np.full(r - 1, 100.0)
    pos = wobble[:, None, :] + np.array([[100.0 * j, 0.0, 0.0] for j in range(r)])[None]
    obs = np.ones((f, r), bool)
    kk, jj, a, b = _gap_samples(f, 2, 30, 55)
    obs[kk, 2] = False
    dl, dr = fillers.donors(obs, jj, a, b)
    assert (dl == 1).all() and (dr == 3).all()
    for donor in (dl, dr):
        np.testing.assert_allclose(fillers.pattern(pos, kk, jj, a, b, donor), pos[kk, 2], atol=1e-9)
    left, right = gr._nearest_observed_along_rope(obs)
    est = fillers.neighbours_motion(pos, obs, left, right, rest, kk, jj, a, b)
    np.testing.assert_allclose(est, pos[kk, 2], atol=1e-9)
    spline_err = np.abs(fillers.spline(pos, obs, kk, jj, a, b) - pos[kk, 2]).max()
    assert spline_err > 10.0  # the rough motion is not smooth: a clear case for pattern fill


def test_structural_moves_onto_the_rest_length_balls_only_when_outside():
    pos = np.zeros((1, 3, 3))
    pos[0, 0] = [0.0, 0.0, 0.0]
    pos[0, 2] = [180.0, 0.0, 0.0]  # neighbours 180 apart, rest 100 each: nearly taut
    kk, jj = np.array([0, 0]), np.array([1, 1])
    est = np.array([[90.0, 60.0, 0.0], [90.0, 10.0, 0.0]])
    out = fillers.structural(est, pos, kk, jj, np.array([100.0, 100.0]), passes=20)
    assert np.linalg.norm(out[0] - pos[0, 0]) <= 100.0 + 1e-6
    assert np.linalg.norm(out[0] - pos[0, 2]) <= 100.0 + 1e-6
    assert out[0, 1] == pytest.approx(np.sqrt(100.0 ** 2 - 90.0 ** 2), abs=0.5)  # on both spheres
    np.testing.assert_array_equal(out[1], est[1])  # inside both balls: unchanged


def _take(kind, f=900, r=6, seed=0):
    """(F, R, 3) hand-made takes. 'smooth': every trace on its own slow sinusoid (the neighbours say
    nothing about it, a cubic does); 'rigid': the whole rope moves rigidly along a rough path."""
    rng = np.random.default_rng(seed)
    t = np.arange(f, dtype=np.float64)[:, None]
    base = np.array([[100.0 * j, 0.0, 0.0] for j in range(r)])[None]
    if kind == "smooth":
        phase = rng.uniform(0, 2 * np.pi, size=(1, r, 3))
        amp = rng.uniform(20, 40, size=(1, r, 3))
        return base + amp * np.sin(2 * np.pi * t[:, :, None] / 150.0 + phase)
    wobble = np.cumsum(rng.normal(size=(f, 3)) * 6.0, axis=0)
    return base + wobble[:, None, :]


@pytest.mark.parametrize("kind, best", [("smooth", ("spline", "structural_spline", "hermite", "pattern_spline")),
                                        ("rigid", ("pattern_left", "pattern_right", "pattern_both", "local_frame",
                                                   "neighbours", "structural_neighbours", "structural_pattern"))])
def test_self_validation_picks_the_filler_that_suits_the_motion(kind, best):
    pos = _take(kind)
    f, r, _ = pos.shape
    missing = np.zeros((f, r), bool)
    missing[400:420, 3] = True
    rest = np.full(r - 1, 1000.0)  # slack: the structural step has nothing to say
    arr = _arrays(pos, missing)
    weights = gr.repair_gaps(arr, rest)
    group = 3 * (len(gr.BUCKET_EDGES) + 1) + gr.bucket_of(np.array([20]))[0]
    w = dict(zip(gr.CANDIDATES, weights[group], strict=True))
    assert sum(w[name] for name in best) > 0.9, w
    err = np.linalg.norm(arr.pos[400:420, 3] - pos[400:420, 3], axis=1).max()
    obs = ~missing
    kk, jj, a, b = _gap_samples(f, 3, 400, 420)
    worst_other = max(np.linalg.norm(fillers.linear(pos, kk, jj, a, b) - pos[kk, 3], axis=1).max(),
                      np.linalg.norm((fillers.spline if kind == "rigid" else
                                      lambda p, o, *s: fillers.pattern(p, *s, fillers.donors(o, s[1], s[2], s[3])[0]))
                                     (pos, obs, kk, jj, a, b) - pos[kk, 3], axis=1).max())
    assert err < 0.25 * worst_other


def _swing_then_rest(seed, f=1200, r=6, jitter=0.5):
    """(truth, capture) (F, R, 3): every trace on its own fast sinusoid (8 mm a frame) for the first half of
    the take, then the rope at rest; the capture has `jitter` mm of noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(f, dtype=np.float64)[:, None, None]
    phase = rng.uniform(0, 2 * np.pi, size=(1, r, 3))
    base = np.array([[100.0 * j, 0.0, 0.0] for j in range(r)])[None]
    truth = base + 200.0 * np.sin(2 * np.pi * np.minimum(t, f // 2) / 150.0 + phase)
    return truth, truth + rng.normal(0, jitter, size=truth.shape)


def test_a_gap_at_rest_is_judged_by_the_validation_gaps_at_rest(monkeypatch):
    """One trace, two 30-frame gaps of one length bucket: one in a fast swing, where the cubic spline is
    best, one where the rope rests, where the spline turns the end samples' jitter into a bulge and a
    straight line (or the still neighbours' motion) is exact. Scored on the validation gaps near its own
    end speed, the gap at rest gets the fillers that suit rest; with one weight set per group it gets
    the spline's bulge."""
    def errors(kernel):
        monkeypatch.setattr(gr, "SPEED_KERNEL", kernel)
        rest, swing = [], []
        for seed in range(6):
            truth, pos = _swing_then_rest(seed)
            missing = np.zeros(pos.shape[:2], bool)
            missing[300:330, 3] = True
            missing[900:930, 3] = True
            arr = _arrays(pos, missing)
            gr.repair_gaps(arr, np.full(pos.shape[1] - 1, 1000.0))
            rest.append(np.linalg.norm(arr.pos[900:930, 3] - truth[900:930, 3], axis=1).mean())
            swing.append(np.linalg.norm(arr.pos[300:330, 3] - truth[300:330, 3], axis=1).mean())
        return np.median(rest), np.median(swing)

    rest_matched, swing_matched = errors(np.log(2.0))
    rest_pooled, swing_pooled = errors(1e9)  # every validation gap counts alike: one weight set per group
    assert rest_matched < 2.0  # four times the jitter
    assert rest_matched < 0.25 * rest_pooled
    assert swing_matched < 1.1 * swing_pooled


def test_repair_never_moves_observed_samples():
    rng = np.random.default_rng(5)
    pos = _take("smooth", f=600, r=7) + rng.normal(size=(600, 7, 3))
    missing = rng.random((600, 7)) < 0.05
    missing[100:160, 2:5] = True  # a long block
    missing[:30, 0] = True  # open at the start
    missing[-20:, 6] = True  # open at the end
    arr = _arrays(pos, missing)
    before = arr.pos.copy()
    gr.repair_gaps(arr, np.full(6, 150.0))
    np.testing.assert_array_equal(arr.pos[~missing], before[~missing])
    assert np.isfinite(arr.pos).all()
    assert (arr.status == np.where(missing, INVENTED, OBSERVED)).all()


def test_physical_take_repair_beats_spline_and_pattern_fill():
    """A simulated jump-rope take (noise-free truth plus 0.5 mm measurement noise): one marker held
    back 30 frames at several moments of the swing; the repair is scored against the truth, as the
    accuracy benchmark does, next to the two baselines on the same labelled data."""
    from ropemocap_addon.core.bench import baselines
    from ropemocap_addon.core.synth import generate

    _session, truth = generate("jump_rope", seconds=6)
    true = truth.rope.astype(np.float64)
    f, r, _ = true.shape
    noisy = true + np.random.default_rng(1).normal(scale=0.5, size=true.shape)  # mm
    rest = np.array([np.linalg.norm(true[:, j + 1] - true[:, j], axis=1).max() for j in range(r - 1)])
    ours, spline, pattern = [], [], []
    start0 = int(truth.idle_frame) + 120
    for i, start in enumerate(range(start0, f - 60, 97)):
        j = 2 + (i * 5) % (r - 4)  # an inner marker, a different one each time
        missing = np.zeros((f, r), bool)
        missing[start:start + 30, j] = True
        arr = _arrays(noisy.astype(np.float32), missing)
        gr.repair_gaps(arr, rest)
        dense = noisy.copy()
        dense[missing] = np.nan
        donors, w = baselines.neighbour_donors(j, 1, r, j)
        sl = slice(start, start + 30)
        err = lambda est, sl=sl, j=j: float(np.linalg.norm(est - true[sl, j], axis=1).mean())  # noqa: E731
        ours.append(err(arr.pos[sl, j]))
        spline.append(err(baselines.spline_fill(dense[:, j], start, start + 30)))
        pattern.append(err(baselines.pattern_fill(dense[:, j], start, start + 30, [dense[:, d] for d in donors], w)))
    assert len(ours) >= 5
    ours_m, spline_m, pattern_m = np.mean(ours), np.mean(spline), np.mean(pattern)
    print(f"jump_rope, 1 marker x 30 frames, {len(ours)} gaps: ours {ours_m:.1f} mm, "
          f"spline {spline_m:.1f}, pattern {pattern_m:.1f}")
    assert ours_m < 0.9 * spline_m
    assert ours_m < 0.9 * pattern_m


@pytest.mark.parametrize("n_traces", [1, 2, 3])
@pytest.mark.parametrize("n_frames", [5, 12, 300])
def test_tiny_takes_and_ropes_are_repaired_without_touching_observed(n_traces, n_frames):
    rng = np.random.default_rng(n_traces * 100 + n_frames)
    pos = rng.normal(size=(n_frames, n_traces, 3)).cumsum(axis=0)
    missing = rng.random((n_frames, n_traces)) < 0.3
    missing[0] = False  # at least one observed sample per trace
    arr = _arrays(pos, missing)
    before = arr.pos.copy()
    gr.repair_gaps(arr, np.full(n_traces - 1, 5.0))
    assert np.isfinite(arr.pos).all()
    np.testing.assert_array_equal(arr.pos[~missing], before[~missing])


def test_pattern_spline_exact_when_the_offset_to_the_neighbours_is_cubic():
    rng = np.random.default_rng(2)
    f, r = 70, 3
    t = np.arange(f, dtype=np.float64)[:, None]
    wobble = np.cumsum(rng.normal(size=(f, 3)) * 15.0, axis=0)  # rough: neither spline nor Hermite follow it
    pos = np.repeat(wobble[:, None, :], r, axis=1) + np.array([[0.0, 0, 0], [100, 0, 0], [200, 0, 0]])[None]
    pos[:, 1] += 0.001 * (t - 30) ** 3 + 0.05 * t  # j = 1 drifts from its neighbours along a cubic
    obs = np.ones((f, r), bool)
    kk, jj, a, b = _gap_samples(f, 1, 25, 50)
    obs[kk, 1] = False
    dl, dr = fillers.donors(obs, jj, a, b)
    w = fillers.arc_weights(np.array([0.0, 100.0, 200.0]), jj, dl, dr)
    est = fillers.spline(pos, obs, kk, jj, a, b, donor_l=dl, donor_r=dr, w_right=w)
    np.testing.assert_allclose(est, pos[kk, 1], atol=1e-6)
    assert np.abs(fillers.pattern(pos, kk, jj, a, b, dl) - pos[kk, 1]).max() > 1.0  # a linear offset is not
