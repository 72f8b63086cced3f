"""A picture of one recording: every marker on three axes, the hands' speeds, the skeleton."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dmp_handover.recordings import contract
from dmp_handover.recordings.reader import Recording

_SEGMENT_COLOURS = {"shoulder": "tab:green", "elbow": "tab:orange", "hand": "tab:blue"}
_SUBJECT_STYLES = {"giver": "-", "receiver": "--"}


def _to_mocap(points: np.ndarray, position: np.ndarray, quaternion: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(quaternion).apply(points) + position


def plot_recording(recording: Recording, path: str | Path) -> Path:
    """Save a figure of ``recording``: x, y, z of every marker and the hands' speeds.

    The giver's Kinect hand (HAND_RIGHT, taken to ``mocap`` with ``camera_in_mocap``) is drawn
    as dots; vertical lines mark the onsets and the exchange time from ``/experiment/info``.

    Parameters
    ----------
    recording : Recording
    path : path-like
        Image file to write (PNG).

    Returns
    -------
    Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    for (subject, segment), track in sorted(recording.markers.items()):
        for k in range(3):
            axes[k].plot(
                track.t,
                track.position[:, k],
                _SUBJECT_STYLES.get(subject, ":"),
                color=_SEGMENT_COLOURS.get(segment, "grey"),
                lw=1.2,
                label=f"{subject} {segment}" if k == 0 else None,
            )
        if segment == "hand":
            speed = np.linalg.norm(np.diff(track.position, axis=0), axis=1) / np.diff(track.t)
            kernel = np.ones(5) / 5.0  # 50 ms moving average against the mocap noise
            axes[3].plot(
                track.t[1:],
                np.convolve(speed, kernel, mode="same"),
                _SUBJECT_STYLES.get(subject, ":"),
                color="tab:blue",
                label=f"{subject} hand",
            )
    camera = recording.camera_in_mocap
    if recording.skeleton is not None and camera is not None:
        t, hand = recording.skeleton.joint("HAND_RIGHT")
        if t.size:
            in_mocap = _to_mocap(hand, *camera)
            for k in range(3):
                axes[k].plot(
                    t, in_mocap[:, k], ".", ms=2.5, color="tab:red",
                    label="giver hand (Kinect)" if k == 0 else None,
                )  # fmt: skip
    info = recording.info or {}
    marks = {"exchange": recording.exchange_time}
    marks.update({f"{s} onset": v for s, v in (info.get("onset_time") or {}).items()})
    for ax in axes:
        for label, value in marks.items():
            if value is not None:
                ax.axvline(value, color="k" if label == "exchange" else "0.6", lw=0.8, ls=":")
    for k, axis in enumerate("xyz"):
        axes[k].set_ylabel(f"{axis} (m)")
    axes[3].set_ylabel("hand speed (m/s)")
    axes[3].set_xlabel("time since the first message (s)")
    axes[0].legend(fontsize=7, ncol=4, loc="upper left")
    axes[3].legend(fontsize=7)
    title = f"{recording.name}: {info.get('scenario', '')} (frame {contract.MOCAP_FRAME})"
    axes[0].set_title(title + "; dotted lines: onsets (grey), exchange (black)", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
