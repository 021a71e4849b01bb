"""The frames of one episode: recorded tick columns in, LeRobot feature arrays out.

`EpisodeFrames` is fed the episode's tick batches in order (as `EpisodeReader.iter_arrays`
gives them) and keeps what spans batches: the previous tick (gaps, true timestamps) and the
previous command pose (velocities). It also sums up what the episodes table stores per episode:
the gains of the first tick and whether they stayed, the gaps, and the task scene's success.
The feature layout is in `recordings.dataset.lerobot_layout`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from controller.links import NUM_LINKS
from controller.quaternion import quat_to_rotvec
from recordings.dataset.lerobot_layout import OBJECTS_KEY, SCENE_KEY
from recordings.errors import RecordingError
from server.loop.timing import STAGES

__all__ = ["FRAME_COLUMNS", "GAIN_COLUMNS", "SCENE_COLUMNS", "EpisodeFrames", "EpisodeSummary"]

FRAME_COLUMNS = ["tick", "frame_seq", "q", "qd", "link_positions", "link_quats",
                 "pelvis_linear_velocity", "pelvis_angular_velocity", "action", "target_velocity",
                 "target_positions", "target_quats", *(f"stage_ms.{s}" for s in STAGES)]
"""The tick columns the frames are made of."""
GAIN_COLUMNS = ["kp", "kd", "eta"]
"""The tick columns the summary's gains come from (read with `gains=True` only)."""
SCENE_COLUMNS = ["objects", "scene_success", "scene_count"]
"""The tick columns of a scene with objects (read only then; every episode reads `scene`)."""


@dataclass
class EpisodeSummary:
    """What one pass over an episode found.

    Attributes:
        frames: Frames (recorded ticks).
        first_tick, last_tick: Loop tick index of the first and last frame.
        gaps: (frame_index, ticks missing right before it) for every gap in the recording.
        kp, kd, eta: (J,) gains of the first tick, in the export's joint order.
        gains_constant: Whether every tick had exactly those gains.
        scene_success: A frame of a scene with objects had the task's success (None: no
            objects, no task).
        first_success_frame: The first such frame (None if none).
    """

    frames: int = 0
    first_tick: int | None = None
    last_tick: int | None = None
    gaps: list[tuple[int, int]] = field(default_factory=list)
    kp: np.ndarray | None = None
    kd: np.ndarray | None = None
    eta: np.ndarray | None = None
    gains_constant: bool = True
    scene_success: bool | None = None
    first_success_frame: int | None = None

    @property
    def missing_ticks(self) -> int:
        return sum(n for _, n in self.gaps)


def _relative_rotation(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """q ⊗ conj(p) for (..., 4) unit quaternions (w, x, y, z): the rotation from p to q in the
    world frame. Written out because `controller.quat_mul`'s einsum takes ~3 µs a quaternion,
    a third of the whole export's time for 10^5 link poses."""
    w1, x1, y1, z1 = (q[..., i] for i in range(4))
    w2, x2, y2, z2 = (p[..., i] for i in range(4))
    return np.stack([w1 * w2 + x1 * x2 + y1 * y2 + z1 * z2,
                     -w1 * x2 + x1 * w2 - y1 * z2 + z1 * y2,
                     -w1 * y2 + x1 * z2 + y1 * w2 - z1 * x2,
                     -w1 * z2 - x1 * y2 + y1 * x2 + z1 * w2], axis=-1)


class EpisodeFrames:
    """Feature arrays of one episode's frames, batch by batch.

    Args:
        fps: The dataset's frame rate = the policy rate [Hz].
        order: Joint indices taking model order to the export's order (LeRobot's G1 order), or
            None to keep the model's order.
        episode: The episode's id, for error messages.
        gains: Also sum up the gains (the batches then hold `GAIN_COLUMNS` too).
        scene: The episode's task scene (its meta); every frame must be in it.
        objects: The scene's object count; > 0 adds `observation.objects_state` and
            `complementary_info.scene` (the batches then hold `SCENE_COLUMNS` too).

    Raises (when called):
        RecordingError: The ticks do not increase (then the recording is no time series), or a
            frame is in another scene than the episode's (the scene changed mid-episode), or
            lacks its objects' state.
    """

    def __init__(self, fps: int, order: np.ndarray | None = None, episode: str = "?",
                 gains: bool = False, scene: str = "none", objects: int = 0):
        self.fps = fps
        self.order = order
        self.episode = episode
        self.gains = gains
        self.scene = scene
        self.objects = objects
        self.columns = [*FRAME_COLUMNS, *(GAIN_COLUMNS if gains else ()), "scene",
                        *(SCENE_COLUMNS if objects else ())]
        self.summary = EpisodeSummary(scene_success=False if objects else None)
        self._prev_tick: int | None = None
        self._prev_pose: np.ndarray | None = None  # (6, 7) command pose of the previous frame
        self._prev_valid = False

    def _joints(self, x: np.ndarray) -> np.ndarray:
        return x if self.order is None else x[:, self.order]

    def __call__(self, a: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The features of one batch of ticks (numpy columns of `self.columns`), plus
        "timestamp" (float64, [s] since the episode's first tick)."""
        n = len(a["tick"])
        s = self.summary
        ticks = a["tick"].astype(np.int64)
        if s.first_tick is None:
            s.first_tick = int(ticks[0])
            if self.gains:
                s.kp, s.kd, s.eta = (self._joints(a[k][:1])[0].copy() for k in GAIN_COLUMNS)
        if self.gains and s.gains_constant:
            s.gains_constant = all(np.array_equal(self._joints(a[k]),
                                                  np.broadcast_to(getattr(s, k), (n, len(s.kp))))
                                   for k in GAIN_COLUMNS)
        previous = np.concatenate([[ticks[0] - 1 if self._prev_tick is None
                                    else self._prev_tick], ticks[:-1]])
        step = ticks - previous  # 1 everywhere but after a gap
        if (step <= 0).any():
            i = int(np.argmax(step <= 0))
            raise RecordingError(f"episode {self.episode}: tick {ticks[i]} follows tick "
                                 f"{previous[i]} (frame {s.frames + i}); an episode's ticks must "
                                 "increase, so this one cannot be exported with true timestamps")
        missing = step - 1
        for i in np.flatnonzero(missing > 0):
            s.gaps.append((s.frames + int(i), int(missing[i])))

        valid = ~np.isnan(a["target_positions"]).any(axis=(1, 2))
        own = np.concatenate([a["link_positions"], a["link_quats"]], axis=2)
        command = np.concatenate([a["target_positions"], a["target_quats"]], axis=2)
        pose = np.where(valid[:, None, None], command, own)  # (n, 6, 7)
        before = np.concatenate([pose[:1] if self._prev_pose is None else self._prev_pose[None],
                                 pose[:-1]])
        valid_before = np.concatenate([[valid[0] if self._prev_tick is None
                                        else self._prev_valid], valid[:-1]])
        dt = step[:, None, None] / self.fps
        linear = (pose[:, :, :3] - before[:, :, :3]) / dt
        angular = quat_to_rotvec(_relative_rotation(pose[:, :, 3:], before[:, :, 3:])) / dt
        velocity = np.concatenate([linear, angular], axis=2)  # (n, 6, 6), world frame
        # No velocity across a switch between the command and the robot's own poses, nor at
        # the episode's first frame (no previous one).
        velocity[valid != valid_before] = 0.0
        if self._prev_tick is None:
            velocity[0] = 0.0

        pelvis = np.concatenate([a["link_positions"][:, 0], a["link_quats"][:, 0],
                                 a["pelvis_linear_velocity"], a["pelvis_angular_velocity"]], axis=1)
        latency = np.nan_to_num(np.stack([a[f"stage_ms.{st}"] for st in STAGES], axis=1), nan=0.0)
        flags = np.stack([valid, a["frame_seq"] >= 0, missing], axis=1)
        out = {
            "action": self._joints(a["action"]),
            "observation.environment_state": np.concatenate(
                [pose.reshape(n, NUM_LINKS * 7), velocity.reshape(n, NUM_LINKS * 6)], axis=1),
            "complementary_info.target_velocity": self._joints(a["target_velocity"]),
            "complementary_info.latency_ms": latency,
            "complementary_info.flags": flags,
        }
        if self.order is None:
            out["observation.state"] = np.concatenate([a["q"], a["qd"], pelvis], axis=1)
        else:
            out["observation.state"] = self._joints(a["q"])
            out["complementary_info.joint_velocity"] = self._joints(a["qd"])
            out["complementary_info.pelvis"] = pelvis
        out |= self._scene(a, ticks)
        out = {k: v.astype(np.float32) for k, v in out.items()}
        out["timestamp"] = (ticks - s.first_tick) / self.fps
        self._prev_tick, self._prev_pose, self._prev_valid = int(ticks[-1]), pose[-1], valid[-1]
        s.frames += n
        s.last_tick = int(ticks[-1])
        return out

    def _scene(self, a: dict[str, np.ndarray], ticks: np.ndarray) -> dict[str, np.ndarray]:
        """The object features of a batch; checks every frame is in the episode's scene."""
        s = self.summary
        expected = None if self.scene == "none" else self.scene
        scenes = a.get("scene")  # always in `self.columns`; a caller's own batch may lack it
        other = np.zeros(len(ticks), bool) if scenes is None else np.array(
            [v != expected for v in scenes], bool)
        if other.any():
            i = int(np.argmax(other))
            raise RecordingError(
                f"episode {self.episode}: frame {s.frames + i} (tick {ticks[i]}) is in scene "
                f"{a['scene'][i] or 'none'!r}, the episode started in {self.scene!r}: the scene "
                "changed mid-episode, so its frames have no one layout; record one scene per "
                "episode")
        if not self.objects:
            return {}
        objects = a["objects"]
        n = len(objects)
        missing = np.isnan(objects).any(axis=(1, 2)) | (a["scene_success"] < 0)
        if missing.any():
            i = int(np.argmax(missing))
            raise RecordingError(f"episode {self.episode}: frame {s.frames + i} (tick "
                                 f"{ticks[i]}) has no object state")
        success = a["scene_success"] > 0
        if success.any():
            if s.first_success_frame is None:
                s.first_success_frame = s.frames + int(np.argmax(success))
            s.scene_success = True
        return {OBJECTS_KEY: objects.reshape(n, -1),
                SCENE_KEY: np.stack([success, a["scene_count"]], axis=1)}
