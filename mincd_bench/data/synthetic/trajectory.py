"""Camera trajectories: a smooth closed loop per sequence, through the free space of a room.

Walk (:class:`~mincd_bench.data.synthetic.scene.CameraPath` ``mode="walk"``): a periodic cubic
spline through 7 random free control points (:class:`FreeSpace`), the look-at target a spline
through points of interest ahead. Orbit: control points on a ring around ``camera.centre``.
A frame's pose depends only on (seed, scene, sequence, frame index), so asking for more frames
later extends the sequences and keeps every frame already written.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mincd_bench.data.synthetic.scene import SceneSpec
from mincd_bench.data.synthetic.seeds import crc

N_CTRL = 7  # control points of a loop
KNOTS = np.linspace(0, 1, N_CTRL + 1)
U_DENSE = np.linspace(0, 1, 1201)  # where a loop is checked and its arclength measured
U_COARSE = U_DENSE[::8]  # where a loop is checked while its control points are repaired


@dataclass
class Trajectory:
    """A closed smooth camera loop: dense samples of position and look-at target over ``u``."""

    u: np.ndarray  # (N,) spline parameter in [0, 1]
    arclen: np.ndarray  # (N,) metres from u = 0
    pos: object  # CubicSpline u -> (3,) camera centre, world
    target: object  # CubicSpline u -> (3,) look-at point, world
    start: float  # arclength of frame 0
    speed: float  # metres per frame
    phases: np.ndarray  # handheld wobble phases

    def pose(self, frame: int) -> np.ndarray:
        """``(4, 4)`` camera-to-world of frame ``frame`` (x right, y down, z forward)."""
        length = self.arclen[-1]
        s = (self.start + self.speed * frame) % length
        u = float(np.interp(s, self.arclen, self.u))

        def wave(period, phase):  # periodic in the loop length, so nothing jumps where it closes
            k = max(1, round(length / period))
            return np.sin(2 * np.pi * k * s / length + phase)

        p = self.pos(u) + 0.004 * np.array(
            [wave(0.61, self.phases[0]), wave(0.73, self.phases[1]), wave(0.89, self.phases[2])]
        )
        f = self.target(u) - p
        f /= np.linalg.norm(f)
        x = np.cross(f, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(f, x)
        roll = math.radians(3.0) * wave(2.3, self.phases[3]) + math.radians(1.5) * wave(
            0.9, self.phases[4]
        )
        c, sn = math.cos(roll), math.sin(roll)
        x, y = c * x + sn * y, -sn * x + c * y
        out = np.eye(4)
        out[:3, 0], out[:3, 1], out[:3, 2], out[:3, 3] = x, y, f, p
        return out


def _boxes(spec: SceneSpec, walkable: bool) -> np.ndarray:
    """World AABBs ``(M, 6)`` (min xyz, max xyz) of obstacle (or walkable) parts."""
    out = []
    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    for p in spec.parts:
        if p.walkable if walkable else (p.obstacle and not p.walkable):
            c = (corners * p.size) @ p.pose[:3, :3].T + p.pose[:3, 3]
            out.append(np.concatenate([c.min(0), c.max(0)]))
    return np.array(out).reshape(-1, 6)


class FreeSpace:
    """Where the camera of a scene may be: at least ``camera.margin`` from the walls, 0.35 m under
    the ceiling, 0.3 m clear of obstacles and (when asked) at ``camera.height`` above the floor or
    the walkable part (stairs, landings) under it."""

    def __init__(self, spec: SceneSpec):
        self.room = spec.room
        self.camera = spec.camera
        self.obstacles = _boxes(spec, walkable=False)
        self.walkable = _boxes(spec, walkable=True)

    def ground(self, xy: np.ndarray) -> np.ndarray:
        """Height of the floor under points ``xy (N, 2)``: 0 or the top of a walkable part."""
        g = np.zeros(len(xy))
        for b in self.walkable:
            inside = (
                (xy[:, 0] >= b[0]) & (xy[:, 0] <= b[3]) & (xy[:, 1] >= b[1]) & (xy[:, 1] <= b[4])
            )
            g = np.where(inside, np.maximum(g, b[5]), g)
        return g

    def ok(self, pts: np.ndarray, check_height: bool = True) -> np.ndarray:
        """``(N,)`` bool: camera centres ``pts (N, 3)`` that are free."""
        room, cam = self.room, self.camera
        m = cam.margin
        good = (
            (pts[:, 0] > m)
            & (pts[:, 0] < room[0] - m)
            & (pts[:, 1] > m)
            & (pts[:, 1] < room[1] - m)
        )
        good &= pts[:, 2] < room[2] - 0.35
        if check_height:
            h = pts[:, 2] - self.ground(pts[:, :2])
            good &= (h > cam.height[0] - 0.2) & (h < cam.height[1] + 0.2)
        if len(self.obstacles):
            lo, hi = self.obstacles[None, :, :3] - 0.3, self.obstacles[None, :, 3:] + 0.3
            inside = np.all((pts[:, None] > lo) & (pts[:, None] < hi), axis=2)
            good &= ~inside.any(axis=1)
        return good


def _loop(points: np.ndarray):
    """The periodic cubic spline ``u -> (3,)`` through ``points (N_CTRL, 3)`` at :data:`KNOTS`."""
    from scipy.interpolate import CubicSpline

    return CubicSpline(KNOTS, np.vstack([points, points[:1]]), bc_type="periodic")


class _LoopSampler:
    """Draws the control points of a loop and its look-at targets, all from one generator."""

    def __init__(self, spec: SceneSpec, rng: np.random.Generator):
        self.rng = rng
        self.camera = spec.camera
        self.space = FreeSpace(spec)
        self.orbit = spec.camera.mode == "orbit"
        self.pois = np.array([p for p, _ in spec.pois]) if spec.pois else np.array([spec.room / 2])
        self.weights = np.array([w for _, w in spec.pois]) if spec.pois else np.ones(1)

    def free(self, pts: np.ndarray) -> np.ndarray:
        return self.space.ok(pts, check_height=not self.orbit)

    def new_point(self, near=None, angle=None) -> np.ndarray | None:
        """A free control point: anywhere (walk), near ``near`` (repair), or on the orbit ring."""
        cam, rng = self.camera, self.rng
        for _ in range(30):
            if self.orbit:
                c = np.asarray(cam.centre)
                rad = rng.uniform(*cam.radius)
                p = np.array(
                    [
                        c[0] + rad * math.cos(angle),
                        c[1] + rad * math.sin(angle),
                        rng.uniform(*cam.height),
                    ]
                )
            else:
                xy = (
                    rng.uniform([0, 0], self.space.room[:2])
                    if near is None
                    else near[:2] + rng.normal(0, 0.4, 2)
                )
                p = np.array(
                    [xy[0], xy[1], self.space.ground(xy[None])[0] + rng.uniform(*cam.height)]
                )
            if self.free(p[None])[0]:
                return p
        return None

    def control_points(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """``(ctrl (N_CTRL, 3), orbit angles or None)``; ctrl None if a point found no free place.
        A walk's points are ordered by angle around their centre, so the loop does not cross
        itself."""
        rng = self.rng
        if self.orbit:
            angles = (
                rng.uniform(0, 2 * np.pi)
                + 2 * np.pi * np.arange(N_CTRL) / N_CTRL
                + rng.normal(0, 0.15, N_CTRL)
            )
            ctrl = [self.new_point(angle=a) for a in angles]
        else:
            angles = None
            ctrl = [self.new_point() for _ in range(N_CTRL)]
        if any(p is None for p in ctrl):
            return None, angles
        ctrl = np.array(ctrl)
        if not self.orbit:
            centre = ctrl.mean(0)
            ctrl = ctrl[np.argsort(np.arctan2(ctrl[:, 1] - centre[1], ctrl[:, 0] - centre[0]))]
        return ctrl, angles

    def repair(self, ctrl: np.ndarray, angles: np.ndarray | None) -> bool:
        """Moves control points next to blocked stretches of the loop (in place); True once the
        coarse loop is free, False after 40 rounds."""
        for _ in range(40):
            bad = ~self.free(_loop(ctrl)(U_COARSE))
            if not bad.any():
                return True
            for seg in np.unique((U_COARSE[bad] * N_CTRL).astype(int) % N_CTRL):
                j = (seg + int(self.rng.integers(2))) % N_CTRL
                p = self.new_point(near=ctrl[j], angle=None if angles is None else angles[j])
                if p is not None:
                    ctrl[j] = p
        return False

    def targets(self, ctrl: np.ndarray) -> np.ndarray:
        """One look-at point per control point: a point of interest ``look_dist`` away (orbit: the
        centre)."""
        cam, rng = self.camera, self.rng
        if self.orbit:
            return (
                np.asarray(cam.centre)
                + np.c_[rng.normal(0, 0.12, (N_CTRL, 2)), rng.normal(0, 0.03, N_CTRL)]
            )
        out = []
        for p in ctrl:
            d = np.linalg.norm(self.pois - p, axis=1)
            good = (d > cam.look_dist[0]) & (d < cam.look_dist[1])
            w = self.weights * good if good.any() else self.weights * (d > cam.look_dist[0] * 0.7)
            if w.sum() <= 0:
                w = np.ones(len(self.pois))
            out.append(
                self.pois[rng.choice(len(self.pois), p=w / w.sum())] + rng.normal(0, 0.08, 3)
            )
        return np.array(out)

    def look_at(self, ctrl: np.ndarray, dense: np.ndarray, step: np.ndarray):
        """A look-at spline for the loop sampled at ``dense`` (20 tries), or None: never closer than
        0.6 m, never steeper than 0.85, turning at most 120 degrees per metre of travel."""
        for _ in range(20):
            target = _loop(self.targets(ctrl))
            look = target(U_DENSE) - dense
            dist = np.linalg.norm(look, axis=1)
            if dist.min() < 0.6 or np.abs(look[:, 2] / dist).max() > 0.85:
                continue
            fwd = look / dist[:, None]  # rotation per metre of travel: keep the view smooth
            turn = np.arccos(np.clip(np.sum(fwd[1:] * fwd[:-1], axis=1), -1, 1))
            if (turn / np.maximum(step, 1e-9)).max() > math.radians(120):
                continue
            return target
        return None


def trajectory(spec: SceneSpec, seed: int, sequence: int, tries: int = 200) -> Trajectory:
    """The smooth closed camera loop of sequence ``sequence`` (1-based) of a scene.

    Raises RuntimeError if no collision-free loop is found in ``tries`` (a style bug).
    """
    rng = np.random.default_rng([seed, crc(spec.style), crc(spec.name), sequence, 17])
    sampler = _LoopSampler(spec, rng)
    for _ in range(tries):
        ctrl, angles = sampler.control_points()
        if ctrl is None or not sampler.repair(ctrl, angles):
            continue
        pos = _loop(ctrl)
        dense = pos(U_DENSE)
        if not sampler.free(dense).all():
            continue
        step = np.linalg.norm(np.diff(dense, axis=0), axis=1)
        arclen = np.concatenate([[0.0], np.cumsum(step)])
        target = sampler.look_at(ctrl, dense, step)
        if target is None:
            continue
        return Trajectory(
            U_DENSE,
            arclen,
            pos,
            target,
            float(rng.uniform(0, arclen[-1])),
            float(spec.camera.speed * rng.uniform(0.85, 1.15)),
            rng.uniform(0, 2 * np.pi, 5),
        )
    raise RuntimeError(f"no collision-free camera loop for scene {spec.name} (style {spec.style})")
