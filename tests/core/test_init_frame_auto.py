"""`--init-frame auto` and the rope found in the take's motion (selection.auto_init_frame,
autodetect.detect_moving_chain), on hand-made takes whose answer is known by construction."""

import argparse
from pathlib import Path

import numpy as np
import pytest

from ropemocap_addon.core import formats
from ropemocap_addon.core.commands import track as track_cmd
from ropemocap_addon.core.errors import CommandError
from ropemocap_addon.core.session import Session
from ropemocap_addon.core.tracker import TrackError, TrackParams
from ropemocap_addon.core.tracker.params import resolve
from ropemocap_addon.core.tracker.selection import auto_init_frame, detect_rope

DATA = Path(__file__).resolve().parents[2] / "tests" / "data"
FPS = 120.0
IDLE_S = 1.0


def swinging_rope_and_rigid_body(seconds=4.0, n_rope=12, seed=0):
    """(Session, rope names, body names): a rope of n_rope markers (spacings 0.2 m ± 15 %, taped
    irregularly) hanging still from a hand for IDLE_S, then swung (a wave runs down it: neighbouring links turn by up
    to 1 rad against each other, so it bends);
    a rigid cluster of 8 markers (a prop, or a body segment) turning and travelling the whole time; and
    6 markers of a standing body far away. Y up, metres."""
    rng = np.random.default_rng(seed)
    spacing = 0.2 * (1 + rng.uniform(-0.15, 0.15, n_rope - 1))
    n = int(seconds * FPS)
    t = np.arange(n) / FPS
    ramp = np.clip((t - IDLE_S) / 0.5, 0, 1)
    hand = np.stack([0.3 * ramp * np.sin(2 * np.pi * 0.8 * (t - IDLE_S)), np.full(n, 2.0), np.zeros(n)], 1)
    rope = np.zeros((n, n_rope, 3))
    rope[:, 0] = hand
    for j in range(n_rope - 1):
        theta = ramp * 1.0 * np.sin(2 * np.pi * 0.8 * (t - IDLE_S) - 0.9 * j)
        rope[:, j + 1] = rope[:, j] + spacing[j] * np.stack([np.sin(theta), -np.cos(theta), 0 * theta], 1)
    shape = rng.uniform(-0.15, 0.15, (8, 3))
    ang = 1.5 * t
    rot = np.zeros((n, 3, 3))
    rot[:, 0, 0], rot[:, 0, 2], rot[:, 2, 0], rot[:, 2, 2] = np.cos(ang), np.sin(ang), -np.sin(ang), np.cos(ang)
    rot[:, 1, 1] = 1
    centre = np.stack([1.5 + 0.3 * np.sin(t), 1.2 + 0.1 * np.sin(2 * t), 0.2 * t], 1)
    body = np.einsum("nij,mj->nmi", rot, shape) + centre[:, None]
    still = np.array([[-2, 1.7, 0], [-2.2, 1.0, 0], [-1.8, 1.0, 0], [-2.1, 0.05, 0], [-1.9, 0.05, 0], [-2, 1.3, 0]])
    frames = [np.vstack([rope[k], body[k], still]) for k in range(n)]
    names = [f"rope{i}" for i in range(n_rope)] + [f"body{i}" for i in range(8)] + [f"still{i}" for i in range(6)]
    session = Session.from_frames(frames, fps=FPS, names=[names] * n, units="m", up_axis="Y")
    return session, names[:n_rope], names[n_rope:]


def picked_names(session, idx):
    return sorted(session.fragment_names[session.fragment_ids[i]] for i in idx)


def test_the_swinging_rope_is_found_and_the_rigid_cluster_is_not():
    session, rope, _body = swinging_rope_and_rigid_body()
    k = int(2.0 * FPS)  # mid-swing: the rope bends, the cluster turns without changing its shape
    res = resolve(TrackParams(), session.fps, session.metres_per_unit, session.n_frames - k)
    idx, note = detect_rope(session, k, res)
    assert picked_names(session, idx) == sorted(rope)
    assert "motion" in note and "keep their shape" in note


def test_init_frame_auto_is_a_still_frame_with_every_rope_marker():
    session, rope, _body = swinging_rope_and_rigid_body()
    frame, note, points = auto_init_frame(session)
    k = session.frame_index(frame)
    assert k < IDLE_S * FPS  # in the idle stretch, where the rope hangs still
    assert f"frame {frame}" in note and "stillest" in note and f"{len(rope)} markers" in note
    # the rope found in the motion, at that frame: every rope marker, no other
    assert np.all((points >= session.offsets[k]) & (points < session.offsets[k + 1]))
    assert picked_names(session, points) == sorted(rope)


def test_track_command_with_init_frame_auto_notes_the_frame(tmp_path):
    session, rope, _body = swinging_rope_and_rigid_body()
    take = tmp_path / "take.csv"
    formats.write(session, take)
    parser = argparse.ArgumentParser()
    track_cmd.add_arguments(parser)
    args = parser.parse_args([str(take), "--out", str(tmp_path / "out"), "--init-frame", "auto", "--select-auto"])
    assert track_cmd.run(args) == 0
    report = (tmp_path / "out" / "report.json").read_text()
    assert "init frame auto: frame" in report and f'"traces": {len(rope)}' in report


def test_a_rigid_cluster_alone_is_refused_naming_what_it_saw():
    session, rope, _body = swinging_rope_and_rigid_body()
    keep = np.array([session.fragment_names[f] not in rope for f in session.fragment_ids])
    frames = [session.frame_points(k)[keep[session.offsets[k]:session.offsets[k + 1]]] for k in range(session.n_frames)]
    names = [[session.fragment_names[f] for f in session.fragment_ids[session.offsets[k]:session.offsets[k + 1]]
              [keep[session.offsets[k]:session.offsets[k + 1]]]] for k in range(session.n_frames)]
    no_rope = Session.from_frames(frames, fps=FPS, names=names, units="m", up_axis="Y")
    with pytest.raises(TrackError, match=r"automatic detection.*select"):
        auto_init_frame(no_rope)


@pytest.mark.parametrize("rel", ["hmv-s16/sample_optitrack_take.csv", "ezc3d/Vicon.c3d"])
def test_real_captures_without_a_rope_refuse_the_auto_init_frame(rel):
    session = formats.read(DATA / rel)
    with pytest.raises(TrackError, match=r"automatic detection found no (rope|chain).*select"):
        auto_init_frame(session)


def test_init_frame_auto_needs_select_auto():
    parser = argparse.ArgumentParser()
    track_cmd.add_selection_arguments(parser)
    args = parser.parse_args(["--init-frame", "auto", "--select-ids", "a", "b", "c"])
    with pytest.raises(CommandError, match="--select-auto"):
        track_cmd.selection_from_args(args)
    args = parser.parse_args(["--init-frame", "auto", "--select-auto"])
    assert track_cmd.selection_from_args(args)[1] == "auto"
    with pytest.raises(SystemExit):
        parser.parse_args(["--init-frame", "soon", "--select-auto"])


def pendulum_rope_and_patch(seconds=4.0, n_rope=8, seed=0):
    """(Session, rope names): a rope of n_rope markers (0.15 m ± 15 %) hanging straight down from a hand for
    IDLE_S, then swung as a stiff pendulum (it stays a straight line: taut, as a swung rope is), and a patch of 10
    body markers 4 cm apart on a curved surface, travelling and turning while each shifts by a few mm against the
    others (skin over a shoulder). Y up, metres."""
    rng = np.random.default_rng(seed)
    spacing = 0.15 * (1 + rng.uniform(-0.15, 0.15, n_rope - 1))
    n = int(seconds * FPS)
    t = np.arange(n) / FPS
    ramp = np.clip((t - IDLE_S) / 0.5, 0, 1)
    theta = ramp * 0.9 * np.sin(2 * np.pi * 0.7 * (t - IDLE_S))
    hand = np.stack([0.15 * theta, np.full(n, 2.0), np.zeros(n)], 1)  # the hand moves with the swing
    along = np.concatenate(([0.0], np.cumsum(spacing)))
    down = np.stack([np.sin(theta), -np.cos(theta), 0 * theta], 1)
    rope = hand[:, None] + along[None, :, None] * down[:, None, :]
    u, v = np.meshgrid(np.arange(5) * 0.04, np.arange(2) * 0.04)
    patch = np.stack([u.ravel(), v.ravel(), 2.0 * (u.ravel() - 0.08) ** 2], 1)
    ang = 0.8 * t
    c, s = np.cos(ang), np.sin(ang)
    turned = np.stack([c[:, None] * patch[None, :, 0] + s[:, None] * patch[None, :, 2],
                       np.broadcast_to(patch[None, :, 1], (n, 10)),
                       -s[:, None] * patch[None, :, 0] + c[:, None] * patch[None, :, 2]], 2)
    phase = rng.uniform(0, 2 * np.pi, (10, 3))
    shift = 0.005 * np.sin(2 * np.pi * 1.3 * t[:, None, None] + phase[None])
    body = turned + shift + np.stack([1.5 + 0.25 * t, 1.4 + 0 * t, 0.5 + 0 * t], 1)[:, None, :]
    frames = [np.vstack([rope[k], body[k]]) for k in range(n)]
    names = [f"rope{i}" for i in range(n_rope)] + [f"skin{i}" for i in range(10)]
    return Session.from_frames(frames, fps=FPS, names=[names] * n, units="m", up_axis="Y"), names[:n_rope]


def test_a_rope_swung_taut_and_straight_is_found_whole():
    # every triple of it keeps its (straight) shape while it moves, as a rigid body's would: a straight line is
    # a taut rope, not a body's cluster
    session, rope = pendulum_rope_and_patch()
    k = int(2.5 * FPS)
    res = resolve(TrackParams(), session.fps, session.metres_per_unit, session.n_frames - k)
    idx, note = detect_rope(session, k, res)
    assert picked_names(session, idx) == sorted(rope)
    frame, _note, points = auto_init_frame(session)
    assert session.frame_index(frame) < IDLE_S * FPS and picked_names(session, points) == sorted(rope)


def test_a_patch_of_skin_markers_is_no_rope():
    # evenly spaced, moving, each within one spacing of its neighbours: only their kept shape tells them apart
    session, rope = pendulum_rope_and_patch()
    keep = np.array([session.fragment_names[f] not in rope for f in session.fragment_ids])
    frames = [session.frame_points(k)[keep[session.offsets[k]:session.offsets[k + 1]]] for k in range(session.n_frames)]
    n = session.n_frames
    skin = Session.from_frames(frames, fps=FPS, names=[[f"skin{i}" for i in range(10)]] * n, units="m",
                               up_axis="Y")
    k = int(2.5 * FPS)
    res = resolve(TrackParams(), skin.fps, skin.metres_per_unit, skin.n_frames - k)
    with pytest.raises(TrackError, match=r"automatic detection.*select"):
        detect_rope(skin, k, res)
    with pytest.raises(TrackError, match=r"automatic detection found no rope.*select"):
        auto_init_frame(skin)


def test_rope_still_at_says_whether_the_init_window_moves():
    from ropemocap_addon.core.tracker.selection import rope_still_at

    session, rope = pendulum_rope_and_patch()
    for k, still in ((10, True), (int(2.5 * FPS), False)):
        res = resolve(TrackParams(), session.fps, session.metres_per_unit, session.n_frames - k)
        o0, o1 = int(session.offsets[k]), int(session.offsets[k + 1])
        points = o0 + np.flatnonzero([session.fragment_names[f] in rope for f in session.fragment_ids[o0:o1]])
        got, why = rope_still_at(session, points, k, res)
        assert got is still and (why == "" if still else "move more than 5 cm" in why)
