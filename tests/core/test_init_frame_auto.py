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
