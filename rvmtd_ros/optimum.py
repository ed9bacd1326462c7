"""The optimum of the navigation task as the robot executes it: fewest compass steps and ``Q*``.

A compass step (:class:`rvmtd_ros.task.HeadingController`) turns in place, drives until
0.5 m is covered and stops short, as a collision, when the laser or the sonar fired in that
control period shows an obstacle within the stopping distance ahead; headings the sensors
show blocked are left out by the action mask. So near walls and doorways a step lands short
of where a disc planner (:mod:`sim_bridge.planning`) puts it, and some steps are not
allowed at all. This module computes the optimum of that step model.

The state is a pose lattice: points a tenth of a straight step apart (4.92 cm), the
robot's heading (one of the 8 compass headings: a step ends facing the heading it drove
along) and the phase of the sonar ring
(which transducers fire next; the ring fires in sequence across steps). Each (state,
action) has one outcome, found by replaying the controller's control periods:

- the motion of a step relative to its start (turn, then drive, each control period's
  pose and each physics step's pose) is the controller's own, run once per pair of
  headings in an empty :class:`sim_bridge.world.World`;
- the obstacle check at each control period of the drive is the ray march of
  :class:`sim_bridge.sensors.RayCaster` from a cell centre, exactly: from a cell centre a
  ray samples the same cell offsets wherever the cell is, so "some laser beam within the
  ahead angle reads under the limit" is a fixed stencil of cells per heading (one per
  forward sonar transducer too), and the check is that stencil's union of blocking cells;
- touching a wall while turning or driving (the simulator's contact, also a collision) is
  the footprint rectangle over the cells, at every 5 degrees of the turn and every
  physics step of the drive;
- the action mask at a step's end is :func:`rvmtd_ros.task.action_mask` of the laser and
  the whole sonar ring read at the lattice pose, by the same ray march (fixed sample
  sequences per ray from a cell centre), so exact at cell centres. The environment's
  mask reads sonar fired in the step's last 0.45 s, at poses up to a few centimetres back,
  and the robot is rarely on a cell centre: along random walks on S1 the two masks differ
  in 7% of the states (0.8% of the headings allowed on the lattice are masked by the
  environment, 0.3% the other way).

Sensor and contact grids are computed on the map's cells (exact from a cell centre); a
lattice point reads the cell that holds it, and a step's end is snapped to the nearest
lattice point (a straight step moves exactly ten points; a cell-sized lattice would drift
8 mm a step). :meth:`Optimum.move` replays a step from any continuous pose on the same
grids, and :meth:`Optimum.rollout` follows the optimal policy without snapping: what it
predicts for a rollout in the environment. Along S1's evaluation starts that prediction
is within a step of the environment's rollout from every start; a goal radius or a
doorway's mask boundary a few centimetres away can cost a step or two elsewhere.
Value iteration over the lattice (:func:`value_iteration`) gives ``V*`` with the task's
rewards and discount, and the number of steps the optimal policy takes.
Results are cached per map, task and controller settings (:func:`optimum_for`).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import asdict, dataclass

import numpy as np
from rvmtd_ros.task import (
    N_HEADINGS,
    ControllerConfig,
    HeadingController,
    heading_angle,
    mask_region,
)
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path
from sim_bridge.maps import OccupancyMap
from sim_bridge.sensors import LaserSpec, SonarSpec
from sim_bridge.world import RobotSpec, World, wrap_angle

#: Version of the step model and of the cache layout; bump it when either changes.
MODEL_VERSION = 2
#: Value-lattice points per (straight) step length.
LATTICE_DIVISIONS = 10
#: Degrees between the footprint's angles checked during a turn.
TURN_ANGLE_STEP = 5.0
#: Steps value larger than any episode: no path to the goal within the step limit.
UNREACHABLE = np.iinfo(np.int16).max


# ---------------------------------------------------------------------- the step's motion
@dataclass
class StepMotion:
    """One compass step in an empty world, relative to its start.

    :param checks: ``(n, 2)`` offsets (metres) of the drive's control periods at which the
        controller looks ahead, the last one where the step is done.
    :param periods: ``(n,)`` control periods run before each check (which sonar group
        fired last).
    :param drive_paths: for each check, ``(m, 2)`` offsets of the physics steps before it
        (the footprint's positions while driving).
    :param turn_angles: world angles (radians) the footprint swept while turning.
    :param turn_positions: ``(m, 2)`` offsets of the centre while turning (it turns in
        place).
    """

    checks: np.ndarray
    periods: np.ndarray
    drive_paths: list
    turn_angles: np.ndarray
    turn_positions: np.ndarray


def simulate_step(start_heading, action, controller=None, control_period=0.1,
                  physics_dt=0.01, robot=None):
    """Run the controller for one step from heading ``start_heading`` (index 0..7, or an
    angle in radians if a float) in an empty world, as :class:`rvmtd_ros.nav_env.
    NavigationEnv` steps it, and record its motion.

    :return: :class:`StepMotion`.
    """
    cfg = controller or ControllerConfig()
    size = 8.0
    res = 0.05
    n = int(size / res)
    occ = OccupancyMap(np.zeros((n, n), dtype=np.int8), res, (-size / 2, -size / 2, 0.0))
    world = World(occ, robot=robot, physics_dt=physics_dt)
    yaw = (heading_angle(start_heading) if isinstance(start_heading, (int, np.integer))
           else float(start_heading))
    world.reset(pose=(0.0, 0.0, yaw))
    ctl = HeadingController(cfg)
    ctl.start(action, world.pose, world.time)
    substeps = max(1, int(round(control_period / physics_dt)))
    checks, periods, paths, path = [], [], [], []
    turn_angles, turn_pos = [yaw], [(0.0, 0.0)]
    m = 0
    while True:
        drive = ctl.phase == 'drive'
        pose = world.pose
        v, om, outcome = ctl.update(pose, world.time, False)
        if drive:
            checks.append(pose[:2].copy())
            periods.append(m)
            paths.append(np.array(path).reshape(-1, 2))
        if outcome is not None:
            if outcome != 'done':
                raise RuntimeError(f'the controller did not finish a step in free space '
                                   f'({outcome})')
            break
        world.command(v, om)
        for _ in range(substeps):
            world.step(physics_dt)
            p = world.pose
            if ctl.phase == 'turn':
                turn_angles.append(p[2])
                turn_pos.append(p[:2].copy())
            else:
                path.append(p[:2].copy())
        m += 1
    return StepMotion(np.array(checks), np.array(periods, dtype=int), paths,
                      np.array(turn_angles), np.array(turn_pos))


# ---------------------------------------------------------------------- grid helpers
def shifted_any(grid, offsets):
    """``out[r, c] = any(grid[r + dr, c + dc] for (dr, dc) in offsets)``, outside the grid
    counting as False."""
    H, W = grid.shape
    out = np.zeros_like(grid, dtype=bool)
    for dr, dc in {(int(a), int(b)) for a, b in offsets}:
        if abs(dr) >= H or abs(dc) >= W:
            continue
        src = grid[max(dr, 0):H + min(dr, 0), max(dc, 0):W + min(dc, 0)]
        out[max(-dr, 0):H + min(-dr, 0), max(-dc, 0):W + min(-dc, 0)] |= src
    return out


def shift(grid, dr, dc, fill=False):
    """``out[r, c] = grid[r + dr, c + dc]``, ``fill`` outside."""
    H, W = grid.shape
    dr, dc = int(dr), int(dc)
    out = np.full_like(grid, fill)
    if abs(dr) < H and abs(dc) < W:
        out[max(-dr, 0):H + min(-dr, 0), max(-dc, 0):W + min(-dc, 0)] = \
            grid[max(dr, 0):H + min(dr, 0), max(dc, 0):W + min(dc, 0)]
    return out


def ray_stencil(origin, angles, limit, res):
    """Cell offsets that rays from ``origin`` (metres from a cell centre) along ``angles``
    sample before their reading reaches ``limit``, as :meth:`RayCaster.cast` samples them
    (every cell width; a hit at sample ``i`` reads ``(i - 0.5) res``)."""
    imax = int(math.floor(limit / res + 0.5 - 1e-9))
    i = np.arange(imax + 1, dtype=np.float32)
    ox = np.float32(0.5 + origin[0] / res)
    oy = np.float32(0.5 + origin[1] / res)
    cos = np.cos(angles).astype(np.float32)[:, None]
    sin = np.sin(angles).astype(np.float32)[:, None]
    col = np.floor(ox + cos * i).astype(int)
    row = np.floor(oy + sin * i).astype(int)
    return np.unique(np.stack([row.ravel(), col.ravel()], axis=1), axis=0)


def footprint_stencil(angle, robot, res):
    """Cell offsets whose cell overlaps the robot's rectangle centred on a cell centre and
    turned to ``angle``."""
    hl, hw = robot.length / 2, robot.width / 2
    n = int(math.ceil((robot.radius + res) / res)) + 1
    dr, dc = np.mgrid[-n:n + 1, -n:n + 1]
    x, y = dc.ravel() * res, dr.ravel() * res
    c, s = math.cos(angle), math.sin(angle)
    # cell square against the rectangle: separating axes of both
    u, v = c * x + s * y, -s * x + c * y
    half = res / 2 * (abs(c) + abs(s))  # the cell's half extent along the robot's axes
    ok = (np.abs(u) < hl + half) & (np.abs(v) < hw + half)
    ok &= (np.abs(x) < res / 2 + hl * abs(c) + hw * abs(s))
    ok &= (np.abs(y) < res / 2 + hl * abs(s) + hw * abs(c))
    return np.stack([dr.ravel()[ok], dc.ravel()[ok]], axis=1)


def heading_hits(points, yaw, config=None, samples=6):
    """Per point, the compass headings it blocks: :func:`rvmtd_ros.task.blocked_headings`
    before its union over the points.

    :return: ``(n, 8)`` bool.
    """
    cfg = config or ControllerConfig()
    P = np.asarray(points, dtype=float).reshape(-1, 2)
    reach, half = mask_region(cfg)
    beta = wrap_angle(np.arange(N_HEADINGS) * np.pi / 4 - yaw)
    u = np.linspace(0.0, cfg.step_length, samples)
    d = np.stack([np.cos(beta), np.sin(beta)], axis=1)
    Q = P[None, None, :, :] - u[None, :, None, None] * d[:, None, None, :]
    dist = np.hypot(Q[..., 0], Q[..., 1])
    rel = wrap_angle(np.arctan2(Q[..., 1], Q[..., 0]) - beta[:, None, None])
    hit = (dist < reach) & (np.abs(rel) <= half)
    return hit.any(axis=1).T


# ---------------------------------------------------------------------- the lattice model
@dataclass(frozen=True)
class StepSettings:
    """Everything a step's outcome depends on besides the map (the cache key's content)."""

    goal: tuple
    goal_radius: float
    max_steps: int
    step_reward: float
    collision_reward: float
    gamma: float
    controller: dict
    robot: dict
    laser: dict
    sonar: dict
    control_period: float
    physics_dt: float
    sonar_per_period: int

    @classmethod
    def of_env(cls, env, gamma=0.99):
        """The settings of a :class:`rvmtd_ros.nav_env.NavigationEnv`."""
        t, w = env.task, env.world

        def plain(obj):
            return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(obj).items()}

        return cls(tuple(float(g) for g in t.goal), float(t.goal_radius), int(t.max_steps),
                   float(t.step_reward), float(t.collision_reward), float(gamma),
                   plain(env.controller.cfg), plain(w.robot), plain(w.laser_spec),
                   plain(w.sonar_spec), float(env.control_period), float(w.physics_dt),
                   int(env.sonar_per_period))

    def key(self, occ_map):
        """Hash of the map's cells, resolution and origin and of these settings."""
        h = hashlib.sha256()
        h.update(json.dumps({'v': MODEL_VERSION, 'turn_angle_step': TURN_ANGLE_STEP,
                             's': asdict(self),
                             'res': float(occ_map.resolution),
                             'origin': [float(v) for v in occ_map.origin]},
                            sort_keys=True, default=float).encode())
        h.update(np.ascontiguousarray(occ_map.occupied).tobytes())
        h.update(str(occ_map.occupied.shape).encode())
        return h.hexdigest()[:24]


class StepModel:
    """The outcome of every compass step from every lattice state (see the module's notes).

    States are ``(phase, heading, row, col)``: ``phase`` indexes the sonar ring's next
    transducer (``phase * g`` with ``g = gcd(ring size, sonar_per_period)``), ``heading`` the
    compass heading the robot faces.

    :param occ_map: the :class:`~sim_bridge.maps.OccupancyMap`.
    :param settings: :class:`StepSettings`.
    """

    def __init__(self, occ_map, settings):
        self.map, self.s = occ_map, settings
        self.cfg = ControllerConfig(**settings.controller)
        self.robot = RobotSpec(**settings.robot)
        self.laser = LaserSpec(**settings.laser)
        self.sonar = SonarSpec(**{k: tuple(v) if isinstance(v, list) else v
                                  for k, v in settings.sonar.items()})
        self.res = res = float(occ_map.resolution)
        self.occ = occ = occ_map.occupied
        self.H, self.W = occ.shape
        n_ring = len(self.sonar.bearings_deg)
        p = settings.sonar_per_period
        self.ring, self.per_period = n_ring, p
        self.g = math.gcd(n_ring, p)
        self.n_phase = n_ring // self.g
        cfg = self.cfg
        limit = cfg.robot_front + cfg.safety_distance
        # obstacle check while driving: laser beams and forward transducers, per heading
        la = self.laser.angles
        la = la[np.abs(wrap_angle(la)) <= cfg.ahead_half_angle]
        bearings = np.radians(np.asarray(self.sonar.bearings_deg, dtype=float))
        self.forward = np.flatnonzero(np.abs(wrap_angle(bearings)) <= cfg.ahead_half_angle)
        n = self.sonar.rays_per_cone
        spread = (np.linspace(-self.sonar.cone / 2, self.sonar.cone / 2, n) if n > 1
                  else np.zeros(1))
        self.laser_block = np.zeros((N_HEADINGS, self.H, self.W), dtype=bool)
        self.sonar_block = np.zeros((N_HEADINGS, n_ring, self.H, self.W), dtype=bool)
        for k in range(N_HEADINGS):
            th = heading_angle(k)
            o = self.laser.offset * np.array([math.cos(th), math.sin(th)])
            self.laser_block[k] = shifted_any(occ, ray_stencil(o, th + la, limit, res))
            for t in self.forward:
                mnt = th + bearings[t]
                o = self.sonar.ring_radius * np.array([math.cos(mnt), math.sin(mnt)])
                self.sonar_block[k, t] = shifted_any(occ, ray_stencil(o, mnt + spread,
                                                                      limit, res))
        # the footprint's overlap with the walls, every TURN_ANGLE_STEP degrees
        self.n_angles = int(round(360 / TURN_ANGLE_STEP))
        self.overlap = np.stack([
            shifted_any(occ, footprint_stencil(math.radians(i * TURN_ANGLE_STEP),
                                               self.robot, res))
            for i in range(self.n_angles)])
        rows, cols = np.mgrid[0:self.H, 0:self.W]
        self.cx, self.cy = occ_map.cell_to_world(rows, cols)
        #: ``(yaw, heading, H, W)``: the action mask of each lattice pose
        self.allowed = self.sensor_mask()
        self.motions = [[simulate_step(j, k, cfg, settings.control_period,
                                       settings.physics_dt, self.robot)
                         for k in range(N_HEADINGS)] for j in range(N_HEADINGS)]
        # the value lattice: a tenth of a step apart, so that a straight step moves it by
        # a whole number of points (snapping to map cells would drift 8 mm a step)
        self.spacing = sp = float(np.hypot(*self.motions[0][0].checks[-1])) / LATTICE_DIVISIONS
        x0, y0, x1, y1 = occ_map.extent
        self.NX = int(math.ceil((x1 - x0) / sp))
        self.NY = int(math.ceil((y1 - y0) / sp))
        self.lx = x0 + (np.arange(self.NX) + 0.5) * sp
        self.ly = y0 + (np.arange(self.NY) + 0.5) * sp
        # the map cell holding each lattice point
        self.lat_col = np.clip(np.floor((self.lx - x0) / res).astype(int), 0, self.W - 1)
        self.lat_row = np.clip(np.floor((self.ly - y0) / res).astype(int), 0, self.H - 1)
        self.lat_allowed = self.allowed[:, :, self.lat_row[:, None], self.lat_col[None, :]]

    def _first_hit(self, origin, angle, imax):
        """Sample index ``(H, W)`` uint8 at which a ray from ``origin`` (metres from each cell
        centre) along world ``angle`` first meets a blocking cell, ``imax + 1`` for none."""
        res = self.res
        i = np.arange(imax + 1, dtype=np.float32)
        col = np.floor(np.float32(0.5 + origin[0] / res)
                       + np.float32(math.cos(angle)) * i).astype(int)
        row = np.floor(np.float32(0.5 + origin[1] / res)
                       + np.float32(math.sin(angle)) * i).astype(int)
        pad = int(np.max(np.abs(np.concatenate([row, col])))) + 1
        if getattr(self, '_pad', -1) < pad:
            self._pad = pad
            self._occ_pad = np.pad(self.occ, pad)  # outside: no return, as free
        P, p = self._occ_pad, self._pad
        first = np.full((self.H, self.W), imax + 1, dtype=np.uint8)
        for n in range(imax, -1, -1):
            np.putmask(first, P[p + row[n]:p + row[n] + self.H, p + col[n]:p + col[n] + self.W],
                       np.uint8(n))
        return first

    def sensor_mask(self):
        """The action mask of every lattice pose, as :func:`rvmtd_ros.task.action_mask`
        computes it from the laser and the whole sonar ring read at the pose (the ray march
        of :class:`~sim_bridge.sensors.RayCaster` from the cell centre: a fixed sample
        sequence per ray), the points near the goal left out.

        :return: ``(yaw, heading, H, W)`` bool, True where allowed.
        """
        cfg, res = self.cfg, self.res
        reach = (cfg.step_length + cfg.robot_front + cfg.safety_distance
                 + max(self.sonar.ring_radius, cfg.mask_margin) + res)
        imax = int(math.ceil(reach / res + 0.5)) + 1
        r_of = np.maximum((np.arange(imax + 1) - 0.5) * res, 0.0)
        bearings = np.radians(np.asarray(self.sonar.bearings_deg, dtype=float))
        n = self.sonar.rays_per_cone
        spread = (np.linspace(-self.sonar.cone / 2, self.sonar.cone / 2, n) if n > 1
                  else np.zeros(1))
        gx, gy = self.s.goal
        near = np.hypot(self.cx - gx, self.cy - gy) <= self.s.goal_radius + reach + res
        near_idx = np.nonzero(near)
        weights = (1 << np.arange(N_HEADINGS)).astype(np.uint8)
        allowed = np.zeros((N_HEADINGS, N_HEADINGS, self.H, self.W), dtype=bool)
        for j in range(N_HEADINGS):
            th = heading_angle(j)
            rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
            bits = np.zeros((self.H, self.W), dtype=np.uint8)

            def add(first, pts, th=th, rot=rot, bits=bits):
                # pts (imax + 1, 2): robot-frame point of a reading at each sample index;
                # a reading under range_min is -inf (REP 117): a point at the sensor
                hits = heading_hits(pts, th, cfg)
                code = np.append(hits.astype(np.uint8) @ weights, np.uint8(0))
                got = code[first]
                world = pts @ rot.T
                f = first[near_idx]
                ok = f <= imax
                wx = self.cx[near_idx][ok] + world[f[ok], 0]
                wy = self.cy[near_idx][ok] + world[f[ok], 1]
                drop = np.hypot(wx - gx, wy - gy) <= self.s.goal_radius
                sel = tuple(ix[ok][drop] for ix in near_idx)
                got[sel] = 0
                np.bitwise_or(bits, got, out=bits)

            lo = self.laser.offset
            for a in self.laser.angles:
                first = self._first_hit(lo * np.array([math.cos(th), math.sin(th)]), th + a,
                                        imax)
                d = np.where(r_of < self.laser.range_min, 0.0, r_of)
                add(first, np.stack([lo + d * math.cos(a), d * math.sin(a)], axis=1))
            for b in bearings:
                mnt = self.sonar.ring_radius * np.array([math.cos(th + b), math.sin(th + b)])
                first = np.minimum.reduce([self._first_hit(mnt, th + b + sp, imax)
                                           for sp in spread])
                d = self.sonar.ring_radius + np.where(r_of < self.sonar.range_min, 0.0, r_of)
                add(first, np.stack([d * math.cos(b), d * math.sin(b)], axis=1))
            blocked = (bits[None] & weights[:, None, None]) > 0
            ok = ~blocked
            ok[:, ~ok.any(axis=0)] = True  # boxed in: every heading (allowed_actions)
            allowed[j] = ok
        return allowed

    def _angle_bin(self, a):
        return int(round(math.degrees(a) / TURN_ANGLE_STEP)) % self.n_angles

    def fired(self, phase, m):
        """Transducers fired by observation number ``m`` (1-based) of a step that started
        with the ring at ``phase``."""
        nxt = phase * self.g + self.per_period * (m - 1)
        return [(nxt + t) % self.ring for t in range(min(self.per_period, self.ring))]

    def outcomes(self, j, k, phase):
        """Step ``k`` from every cell facing heading ``j`` with the ring at ``phase``.

        :return: ``(end check index (H, W) int, collided (H, W) bool, end offsets (n, 2)
            metres, snapped end offsets (n, 2) cells, periods (n,))`` where index ``e``
            refers to the motion's ``checks``.
        """
        mot = self.motions[j][k]
        res = self.res
        cells = np.rint(mot.checks / res).astype(int)  # (n, 2) as (dx, dy) in cells
        last = len(mot.checks) - 1
        end = np.full((self.H, self.W), last, dtype=np.int8)
        open_ = np.ones((self.H, self.W), dtype=bool)
        touched_at = np.zeros((len(mot.checks), self.H, self.W), dtype=bool)
        turn = np.zeros((self.H, self.W), dtype=bool)
        for b in sorted({self._angle_bin(a) for a in mot.turn_angles}):
            turn |= self.overlap[b]
        drive = self.overlap[self._angle_bin(heading_angle(k))]
        touched = turn.copy()
        seen = set()
        for u in range(len(mot.checks)):
            offs = {tuple(v) for v in np.rint(mot.drive_paths[u] / res).astype(int)} - seen
            for dx, dy in offs:
                touched |= shift(drive, dy, dx)
            seen |= offs
            touched_at[u] = touched
            if u == last:
                break
            dx, dy = cells[u]
            blocked = shift(self.laser_block[k], dy, dx)
            for t in self.fired(phase, mot.periods[u]):
                if t in self.forward:
                    blocked |= shift(self.sonar_block[k, t], dy, dx)
            stop = open_ & blocked
            end[stop] = u
            open_ &= ~stop
        collided = (end < last) | np.take_along_axis(touched_at, end[None].astype(int),
                                                     axis=0)[0]
        return end, collided, mot.checks, cells, mot.periods

    @property
    def n_states(self):
        return self.n_phase * N_HEADINGS * self.NY * self.NX

    def state_index(self, phase, heading, iy, ix):
        """Index of lattice state ``(phase, heading, iy, ix)`` in the value arrays."""
        return ((np.asarray(phase) * N_HEADINGS + np.asarray(heading)) * self.NY
                + np.asarray(iy)) * self.NX + np.asarray(ix)

    def transitions(self):
        """Every lattice state's outcome of every action: the stop and the contact of the
        map cell holding the lattice point (:meth:`outcomes`), the end the lattice point
        plus the motion's offset, snapped to the lattice.

        :return: ``(next state (8, n) int32, kind (8, n) int8)``, kind 0 a step, 1 a
            collision, 2 the goal (terminal).
        """
        NY, NX, P, sp = self.NY, self.NX, self.n_phase, self.spacing
        HW = NY * NX
        nxt = np.empty((N_HEADINGS, self.n_states), dtype=np.int32)
        kind = np.empty((N_HEADINGS, self.n_states), dtype=np.int8)
        iy, ix = np.mgrid[0:NY, 0:NX]
        px, py = self.lx[None, :], self.ly[:, None]
        sel = np.ix_(self.lat_row, self.lat_col)
        gx, gy = self.s.goal
        for j in range(N_HEADINGS):
            for k in range(N_HEADINGS):
                for ph in range(P):
                    e, collided, checks, _, periods = self.outcomes(j, k, ph)
                    e, collided = e[sel].astype(int), collided[sel]
                    steps = np.rint(checks / sp).astype(int)
                    iy2 = np.clip(iy + steps[e, 1], 0, NY - 1)
                    ix2 = np.clip(ix + steps[e, 0], 0, NX - 1)
                    ph2 = ((ph * self.g + self.per_period * periods[e]) % self.ring) // self.g
                    goal = np.hypot(px + checks[e, 0] - gx,
                                    py + checks[e, 1] - gy) <= self.s.goal_radius
                    sl = slice((ph * N_HEADINGS + j) * HW, (ph * N_HEADINGS + j + 1) * HW)
                    nxt[k, sl] = self.state_index(ph2, k, iy2, ix2).ravel()
                    kind[k, sl] = np.where(goal, 2, np.where(collided, 1, 0)).ravel()
        return nxt, kind


def fewest_clean_steps(nxt, kind, allowed):
    """Fewest steps to the goal without a collision, by breadth-first search backwards
    from the goal over the allowed collision-free transitions.

    :return: ``(n,)`` float, ``inf`` where no such path exists.
    """
    n = nxt.shape[1]
    ok = np.tile(allowed, (1, n // allowed.shape[1])) & (kind != 1)
    src = np.broadcast_to(np.arange(n, dtype=np.int32), nxt.shape)[ok]
    dst = np.where(kind == 2, np.int32(n), nxt)[ok]
    G = csr_matrix((np.ones(dst.size, dtype=np.int8), (dst, src)), shape=(n + 1, n + 1))
    return shortest_path(G, method='D', unweighted=True, indices=n)[:n]


def value_iteration(nxt, kind, allowed, settings, log=None):
    """``V*`` and the optimal policy's steps on the deterministic lattice.

    The collision-free shortest paths (:func:`fewest_clean_steps`) give a policy whose
    value ``-(1 - gamma^n) / (1 - gamma)`` starts the iteration (``-max|r| / (1 - gamma)``
    where there is none); from such a start the Bellman sweeps only raise values, and
    they stop when the states worth more than ``max_steps`` plain steps stay the same, as
    do their greedy actions and values (a path through a
    collision rarely beats a collision-free one, so a few sweeps), at most ``max_steps``
    sweeps. A state whose best course needs a collision may find wandering forever
    (``-1 / (1 - gamma)``) better than the goal: it does not reach it.

    :param allowed: ``(8, m)`` bool, the action mask of each ``(heading, row, col)``, tiled
        over the ring's phases (``n = phases * m``).
    :return: ``(V (n,) float32, steps (n,) int16, policy (n,) int8, sweeps)``, steps the
        optimal policy takes to the goal (:data:`UNREACHABLE` where it does not get there).
    """
    n = nxt.shape[1]
    g = settings.gamma
    gamma = np.float32(g)
    m = allowed.shape[1]
    table = np.array([settings.step_reward, settings.collision_reward,
                      settings.step_reward, -np.inf], dtype=np.float32)
    L = fewest_clean_steps(nxt, kind, allowed)
    fin = np.isfinite(L)
    worst = max(abs(settings.step_reward), abs(settings.collision_reward)) / (1 - g)
    V = np.full(n + 1, -worst, dtype=np.float32)
    V[:n][fin] = -(1 - g ** L[fin]) / (1 - g) * abs(settings.step_reward)
    V[n] = 0.0
    N = np.full(n + 1, UNREACHABLE, dtype=np.int16)
    N[:n][fin] = np.minimum(L[fin], UNREACHABLE)
    N[n] = 0
    # per (action, state): reward code, 3 for an action the mask leaves out
    code = np.where(np.tile(allowed, (1, n // m)), kind, np.int8(3))
    # the goal ends the episode: its transitions lead to an extra state of value 0
    target = np.where(kind == 2, np.int32(n), nxt)
    cols = np.arange(n)
    policy, sweeps, live_before = None, 0, -1
    floor = np.float32(-(1 - g ** settings.max_steps) / (1 - g) * abs(settings.step_reward))
    for sweeps in range(1, settings.max_steps + 1):
        Q = table[code]
        Q += gamma * V[target]
        a = Q.argmax(axis=0).astype(np.int8)
        best = Q[a, cols]
        nk = N[target[a, cols]].astype(np.int32) + 1
        bestN = np.minimum(nk, UNREACHABLE).astype(np.int16)
        # states worth more than max_steps plain steps (those that reach the goal soon
        # enough; wandering ones tend to -1 / (1 - gamma), below)
        live = best > floor
        change = float(np.max(np.abs(best - V[:n])[live], initial=0.0))
        count = int(live.sum())
        stable = (policy is not None and count == live_before
                  and np.array_equal(a[live], policy[live]))
        V[:n], N[:n], policy, live_before = np.maximum(best, V[:n]), bestN, a, count
        if log:
            log(f'sweep {sweeps}: {count} states worth more than {settings.max_steps} steps, '
                f'largest change {change:.3g}, their policy '
                f'{"unchanged" if stable else "changed"}')
        if stable and change < 1e-4:
            break
    return V[:n], policy_steps(target[policy, cols], n), policy, sweeps


def policy_steps(succ, goal):
    """Steps to ``goal`` along the successor array ``succ`` of a deterministic policy
    (:data:`UNREACHABLE` where it never gets there), by search backwards from the goal."""
    n = succ.size
    G = csr_matrix((np.ones(n, dtype=np.int8), (succ, np.arange(n))), shape=(n + 1, n + 1))
    L = shortest_path(G, method='D', unweighted=True, indices=goal)[:n]
    return np.where(np.isfinite(L), np.minimum(L, UNREACHABLE), UNREACHABLE).astype(np.int16)


# ---------------------------------------------------------------------- the optimum
def default_cache_dir():
    """``$RVMTD_OPTIMUM_CACHE``, else ``$XDG_CACHE_HOME/rvmtd_ros/optimum`` (``~/.cache``)."""
    d = os.environ.get('RVMTD_OPTIMUM_CACHE')
    if d:
        return d
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return os.path.join(base, 'rvmtd_ros', 'optimum')


class Optimum:
    """``V*``, ``Q*`` and the optimal steps of a world's step model (:class:`StepModel`).

    Build it with :func:`optimum_for`. Poses are looked up on the lattice: the cell holding
    ``(x, y)``, the compass heading nearest the yaw, the sonar ring's phase.

    :param model: the :class:`StepModel`. :param V: ``(n_states,)`` float32.
    :param steps: ``(n_states,)`` int16, :data:`UNREACHABLE` where the goal is not reached.
    """

    def __init__(self, model, V, steps, build_s=math.nan, sweeps=0):
        self.model, self.V, self.steps_table = model, V, steps
        self.build_s, self.sweeps = build_s, sweeps

    @classmethod
    def build(cls, occ_map, settings, log=None):
        t0 = time.perf_counter()
        model = StepModel(occ_map, settings)
        nxt, kind = model.transitions()
        allowed = model.lat_allowed.transpose(1, 0, 2, 3).reshape(N_HEADINGS, -1)
        V, steps, _, sweeps = value_iteration(nxt, kind, allowed, settings, log)
        return cls(model, V, steps, time.perf_counter() - t0, sweeps)

    # -- lattice lookups
    def lattice(self, pose, phase=0):
        """``(phase, heading, iy, ix)`` of a pose ``(x, y[, yaw])`` (yaw 0 if absent): the
        nearest lattice point and compass heading."""
        m = self.model
        x, y = float(pose[0]), float(pose[1])
        yaw = float(pose[2]) if len(pose) > 2 else 0.0
        x0, y0 = m.map.origin[0], m.map.origin[1]
        ix = int(np.clip(math.floor((x - x0) / m.spacing), 0, m.NX - 1))
        iy = int(np.clip(math.floor((y - y0) / m.spacing), 0, m.NY - 1))
        j = int(round(yaw / (math.pi / 4))) % N_HEADINGS
        return int(phase) % m.n_phase, j, iy, ix

    def phase_of(self, ring_next):
        """The lattice phase of a sonar ring whose next transducer is ``ring_next``."""
        g = self.model.g
        if int(ring_next) % g:
            raise ValueError(f'ring position {ring_next} is not a multiple of {g}: the '
                             f'ring does not fire {self.model.per_period} at a time')
        return int(ring_next) // g

    def move(self, pose, phase, action):
        """The step model's outcome of ``action`` from a continuous ``pose`` ``(x, y,
        yaw)`` with the ring at ``phase``: each control period's obstacle check and the
        footprint read on the cell holding the robot then, the end where the step ends.

        :return: ``((x, y, yaw), phase, kind)``, kind 0 a step, 1 a collision, 2 the goal.
        """
        m = self.model
        x0, y0 = float(pose[0]), float(pose[1])
        ph, j, _, _ = self.lattice(pose, phase)
        k = int(action)
        mot = m.motions[j][k]
        last = len(mot.checks) - 1
        r0, c0 = (int(v) for v in m.map.world_to_cell(x0, y0))
        touched = any(_at(m.overlap[b], r0, c0)
                      for b in {m._angle_bin(a) for a in mot.turn_angles})
        rows, cols = m.map.world_to_cell(x0 + mot.checks[:last, 0], y0 + mot.checks[:last, 1])
        end = last
        for u in range(last):
            r, c = int(rows[u]), int(cols[u])
            blocked = _at(m.laser_block[k], r, c)
            for t in m.fired(ph, mot.periods[u]):
                if t in m.forward:
                    blocked |= _at(m.sonar_block[k, t], r, c)
            if blocked:
                end = u
                break
        # the footprint on the cells the drive passes, up to and including period end's
        paths, ends = self._drive_paths(j, k)
        path = paths[:ends[end]]
        rows, cols = m.map.world_to_cell(x0 + path[:, 0], y0 + path[:, 1])
        drive = m.overlap[m._angle_bin(heading_angle(k))]
        H, W = drive.shape
        inside = (rows >= 0) & (rows < H) & (cols >= 0) & (cols < W)
        touched = touched or bool(drive[rows[inside], cols[inside]].any())
        x, y = x0 + mot.checks[end, 0], y0 + mot.checks[end, 1]
        ph2 = ((ph * m.g + m.per_period * mot.periods[end]) % m.ring) // m.g
        gx, gy = m.s.goal
        if math.hypot(x - gx, y - gy) <= m.s.goal_radius:
            kind = 2
        else:
            kind = 1 if (end < last or touched) else 0
        return (x, y, heading_angle(k)), ph2, kind

    def _drive_paths(self, j, k):
        """Motion ``(j, k)``'s drive paths end to end ``(n, 2)``, and where each control
        period's path ends in them (cached)."""
        cache = self.__dict__.setdefault('_paths_cache', {})
        if (j, k) not in cache:
            mot = self.model.motions[j][k]
            parts = [np.asarray(p, dtype=float).reshape(-1, 2) for p in mot.drive_paths]
            cache[j, k] = (np.concatenate(parts), np.cumsum([len(p) for p in parts]))
        return cache[j, k]

    def step(self, state, action):
        """The outcome of ``action`` from lattice ``state`` ``(phase, heading, iy, ix)``
        (:meth:`move` from the lattice point): ``(next lattice state, kind)``."""
        ph, j, iy, ix = state
        m = self.model
        pose = (float(m.lx[ix]), float(m.ly[iy]), heading_angle(j))
        end, ph2, kind = self.move(pose, ph, action)
        return self.lattice(end, ph2), kind

    def _index(self, state):
        return int(self.model.state_index(*state))

    def allowed(self, state):
        """The lattice's action mask at ``state`` (bool ``(8,)``)."""
        _, j, iy, ix = state
        return self.model.lat_allowed[j, :, iy, ix].copy()

    def value(self, pose, phase=0):
        return float(self.V[self._index(self.lattice(pose, phase))])

    def q_values(self, pose, phase=0, masked=None):
        """``Q*`` of the 8 headings at a continuous ``pose``: each step's outcome from
        :meth:`move`, the value where it ends from the lattice. Headings the lattice's mask
        leaves out get ``masked`` instead when given, else their ``Q``."""
        s = self.model.s
        q = np.empty(N_HEADINGS)
        for k in range(N_HEADINGS):
            end, ph2, kind = self.move(pose, phase, k)
            r = s.collision_reward if kind == 1 else s.step_reward
            q[k] = r if kind == 2 else r + s.gamma * self.value(end, ph2)
        if masked is not None:
            q[~self.allowed(self.lattice(pose, phase))] = masked
        return q

    def greedy_action(self, pose, phase=0, allowed=None):
        """The heading of largest ``Q*`` among those the lattice's mask allows (and
        ``allowed``, an environment's mask, when given; if none is left, among
        ``allowed``)."""
        q = self.q_values(pose, phase)
        ok = self.allowed(self.lattice(pose, phase))
        if allowed is not None:
            env_ok = np.asarray(allowed, dtype=bool)
            env_ok = env_ok if env_ok.any() else np.ones(N_HEADINGS, dtype=bool)
            ok = ok & env_ok if (ok & env_ok).any() else env_ok
        return int(np.argmax(np.where(ok, q, -np.inf)))

    def rollout(self, pose, phase=0):
        """Steps of the optimal policy in the step model from a continuous ``pose``,
        carrying the position from step to step rather than snapping it (what a rollout in
        the environment should take), ``None`` if the goal is not reached within the step
        limit."""
        pose = (float(pose[0]), float(pose[1]), float(pose[2]) if len(pose) > 2 else 0.0)
        for n in range(1, self.model.s.max_steps + 1):
            pose, phase, kind = self.move(pose, phase, self.greedy_action(pose, phase))
            if kind == 2:
                return n
        return None

    def steps(self, pose, phase=None):
        """Steps the optimal policy takes to the goal from ``pose`` (``None`` if it does not
        get there within the step limit); with ``phase`` ``None``, the fewest over the
        ring's phases."""
        phases = range(self.model.n_phase) if phase is None else [phase]
        n = min(int(self.steps_table[self._index(self.lattice(pose, p))]) for p in phases)
        return n if n <= self.model.s.max_steps else None

    # -- cache
    def save(self, path):
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        tmp = f'{path}.{os.getpid()}.tmp.npz'
        np.savez_compressed(tmp, V=self.V, steps=self.steps_table,
                            build_s=self.build_s, sweeps=self.sweeps,
                            settings=json.dumps(asdict(self.model.s)))
        os.replace(tmp, path)

    @classmethod
    def load(cls, path, occ_map, settings):
        with np.load(path) as d:
            model = StepModel(occ_map, settings)
            if d['V'].shape != (model.n_states,):
                raise ValueError(f'{path}: holds {d["V"].shape} values, the lattice has '
                                 f'{model.n_states} states')
            return cls(model, d['V'], d['steps'], float(d['build_s']), int(d['sweeps']))


def _at(grid, r, c):
    H, W = grid.shape
    return bool(grid[r, c]) if 0 <= r < H and 0 <= c < W else False


def optimum_for(env, gamma=0.99, cache_dir=None, log=None):
    """The :class:`Optimum` of a :class:`~rvmtd_ros.nav_env.NavigationEnv`'s world, task,
    controller and sensing, from the cache (``cache_dir``, default
    :func:`default_cache_dir`; ``False``: no cache) or built and cached."""
    settings = StepSettings.of_env(env, gamma)
    if cache_dir is False:
        return Optimum.build(env.occ_map, settings, log)
    path = os.path.join(cache_dir or default_cache_dir(),
                        f'optimum-{settings.key(env.occ_map)}.npz')
    if os.path.exists(path):
        try:
            return Optimum.load(path, env.occ_map, settings)
        except (OSError, ValueError, KeyError) as exc:
            if log:
                log(f'{path}: not usable ({exc}); rebuilding')
    opt = Optimum.build(env.occ_map, settings, log)
    opt.save(path)
    return opt


class OptimumPolicy:
    """The optimal policy as a learner-like object (``q_values(s)``, ``n_actions``) for
    :func:`rvmtd_ros.evaluate.evaluate_greedy`: it reads the robot's yaw and the sonar
    ring's position from ``env``, which the observation ``(x, y)`` does not carry."""

    n_actions = N_HEADINGS

    def __init__(self, optimum, env):
        self.optimum, self.env = optimum, env

    def q_values(self, s, explore=False):
        """``Q*`` at ``s`` with the robot's yaw and ring phase; headings the lattice's mask
        leaves out rank below every other (a way out if the environment's mask leaves
        nothing else): following them would leave the course the values were computed
        for."""
        pose, phase = self._pose(s)
        q = self.optimum.q_values(pose, phase)
        ok = self.optimum.allowed(self.optimum.lattice(pose, phase))
        return np.where(ok, q, q - 1e4)

    def _pose(self, s=None):
        w = self.env.world
        x, y = (w.pose[0], w.pose[1]) if s is None else (s[0], s[1])
        return (float(x), float(y), float(w.pose[2])), self.optimum.phase_of(w.sonar_next)

    def predicted_steps(self):
        """Steps the optimum predicts from the robot's pose and ring phase now
        (:meth:`Optimum.rollout`)."""
        pose, phase = self._pose()
        return self.optimum.rollout(pose, phase)
