"""Headless rendering of an environment to an RGB array (Pillow), and GIF writing (imageio).

Drawn: the road (lane surfaces, centre lines, stop lines in their signal colour), the true
vehicles (CAVs green, HDVs red, crashed ones outlined in black), the perceived position of every
other vehicle as seen by the first CAV still driving (yellow outlines), so a reader sees how
wrong the CAV's view is, and (``ellipses=True``, the default) the safety ellipse of every CAV
still driving (cyan), as in the paper's Figs. 1 and 4.

The ellipse is the zero level set of the barrier of :mod:`safe_rmm.control.barrier`: centred on
the CAV, axes along / across its lane's heading at the CAV (the controller's frame), semi-axes
``a (v + v0)`` and ``b (v + v0)``. The parameters are those of the neighbour cases the MPC-CBF
constrains the CAV by this tick (:func:`safe_rmm.control.neighbours.select` on the CAV's
perceived state, so one ellipse per active case: preceding, lane change, crossing); with no
constrained neighbour, the preceding-vehicle case (i). Another vehicle's centre inside an ellipse
means a negative barrier. For a robust controller (epsilon > 0) the worst-case set is drawn too
(light cyan): the ellipse grown by the epsilon box, i.e. where a *perceived* centre makes the
robust barrier negative.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

BG, ROAD, LINE = (94, 140, 84), (70, 70, 74), (200, 200, 200)
CAV_C, HDV_C, PERC_C = (40, 200, 90), (220, 50, 50), (250, 220, 40)
ELL_C, ROBUST_C = (0, 200, 255), (150, 230, 255)


def _box(x, y, psi, length, width):
    c, s = np.cos(psi), np.sin(psi)
    hl, hw = length / 2, width / 2
    return [(x + a * hl * c - b * hw * s, y + a * hl * s + b * hw * c)
            for a, b in ((1, 1), (1, -1), (-1, -1), (-1, 1))]


def _view(env) -> tuple[float, float, float, float]:
    """World window (xmin, xmax, ymin, ymax) [m]: the whole road, or around the CAVs."""
    xmin, xmax, ymin, ymax = env.world.road.bounds(8.0)
    if env.layout.signal is not None:  # intersection: the box and the last 40 m of each arm
        half = env.cfg.scenario.half_box + 40.0
        return -half, half, -half, half
    if xmax - xmin > 200:  # long highway: follow the CAVs
        cx = float(np.mean(env.world.state[env.world.cav_idx, 0]))
        xmin, xmax = cx - 60, cx + 90
    if ymax - ymin < 0.25 * (xmax - xmin):
        cy = 0.5 * (ymin + ymax)
        half = 0.125 * (xmax - xmin)
        ymin, ymax = cy - half, cy + half
    return xmin, xmax, ymin, ymax


def render_frame(env, width_px: int = 640, ellipses: bool = True,
                 robust: bool | None = None) -> np.ndarray:
    """RGB frame of the current state, shape (H, W, 3) uint8.

    ``ellipses``: draw the CAVs' safety ellipses; ``robust``: also their epsilon-inflated
    worst-case set (default: when the controller is a robust MPC-CBF).
    """
    world = env.world
    xmin, xmax, ymin, ymax = _view(env)
    scale = width_px / (xmax - xmin)
    height_px = int(round((ymax - ymin) * scale))
    img = Image.new("RGB", (width_px, height_px), BG)
    draw = ImageDraw.Draw(img)

    def px(pts):
        return [((x - xmin) * scale, (ymax - y) * scale) for x, y in pts]

    for lane in world.road.lanes:
        draw.line(px(lane.points), fill=ROAD, width=max(1, int(lane.width * scale)))
    for lane in world.road.lanes:
        draw.line(px(lane.points), fill=LINE, width=1)
    sig = env.layout.signal
    if sig is not None:
        for lane_id, colour in [(g, (60, 230, 60)) for g in sig.green] + [
                (r, (240, 40, 40)) for r in sig.red]:
            lane = world.road.lanes[lane_id]
            s = sig.stop_s[lane_id]
            ends = [lane.position(s, -lane.width / 2), lane.position(s, lane.width / 2)]
            draw.line(px(ends), fill=colour, width=3)
    if ellipses:
        _draw_ellipses(env, draw, px, robust)
    _draw_perceived(env, draw, px)
    for i in range(world.n):
        x, y, psi = world.state[i, :3]
        fill = CAV_C if world.kind[i] == 0 else HDV_C
        outline = (0, 0, 0) if world.crashed[i] else None
        draw.polygon(px(_box(x, y, psi, world.length[i], world.width[i])), fill=fill,
                     outline=outline, width=2)
    draw.text((6, 4), f"t = {world.time:5.2f} s  noise = {env.noise_name}", fill=(255, 255, 255))
    return np.asarray(img)


def _draw_perceived(env, draw, px) -> None:
    world = env.world
    active = [k for k in range(len(world.cav_idx)) if not env.done[k]]
    if not active or not np.any(env.error):
        return
    k = active[0]
    for j in range(world.n):
        if j == world.cav_idx[k]:
            continue
        x, y, vx, vy = env.perceived[k, j]
        psi = np.arctan2(vy, vx) if np.hypot(vx, vy) > 0.5 else world.state[j, 2]
        draw.polygon(px(_box(x, y, psi, world.length[j], world.width[j])), outline=PERC_C,
                     width=2)


def ellipse_points(centre, theta: float, semi_long: float, semi_lat: float,
                   inflate: tuple[float, float] = (0.0, 0.0), n: int = 64) -> np.ndarray:
    """(n, 2) world points of an ellipse around ``centre`` with axes along ``theta`` [rad].

    ``inflate`` = (long, lat) half-widths of a box added by Minkowski sum: the boundary point of
    outward normal ``nu`` moves by ``inflate * sign(nu)`` (the box's support point), so the
    polygon through the points is the inflated set's boundary.
    """
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    u = semi_long * c + inflate[0] * np.sign(c)
    w = semi_lat * s + inflate[1] * np.sign(s)
    ct, st = np.cos(theta), np.sin(theta)
    return np.stack([centre[0] + ct * u - st * w, centre[1] + st * u + ct * w], axis=-1)


def cav_ellipses(env, k: int, robust: bool | None = None
                 ) -> tuple[float, list[tuple[float, float]], tuple[float, float]]:
    """(theta, [(semi_long, semi_lat)] per active case, epsilon box (long, lat)) of CAV ``k``.

    Neighbour selection as the MPC-CBF makes it (perceived state, commit bits, lane change under
    way); see the module doc. Semi-axes and box in [m], theta in [rad]. The box is the barrier's
    epsilon in the frame when ``robust`` (default: the controller is a robust MPC-CBF), else 0.
    """
    from safe_rmm.control.barrier import BarrierConfig
    from safe_rmm.control.crossings import committed_lanes
    from safe_rmm.control.neighbours import select

    world = env.world
    ctrl = getattr(env, "controller", None)
    bc = getattr(ctrl, "barrier", None)
    if not isinstance(bc, BarrierConfig):
        bc = env.cfg.barrier
    robust_ctrl = bool(getattr(getattr(ctrl, "cfg", None), "robust", False)) and hasattr(
        ctrl, "barrier")
    sel_cfg = bc if robust_ctrl else bc.model_copy(update={"epsilon": (0.0, 0.0, 0.0, 0.0)})
    i = int(world.cav_idx[k])
    commits = {int(j): committed_lanes(world.road, int(world.lane[j]), float(world.s[j]),
                                       float(world.state[j, 3]), bc, world.vehicle)
               for j in world.cav_idx}
    changing = bool(env.planner.changing[k]) or abs(float(world.d[i])) > 0.5
    sel = select(world.state[i], i, int(world.lane[i]), float(world.s[i]), float(world.d[i]),
                 changing, env.perceived[k], world.kind, world.road, sel_cfg, world.vehicle,
                 commits)
    v = max(float(world.state[i, 3]), 0.0)
    axes = []
    for nb in sel.neighbours or []:
        scale = (nb.fixed_speed if nb.fixed_speed >= 0 else v) + nb.params.v0
        ax = (nb.params.a * scale, nb.params.b * scale)
        if ax not in axes:
            axes.append(ax)
    if not axes:
        p = bc.preceding
        axes.append((p.a * (v + p.v0), p.b * (v + p.v0)))
    eps = bc.epsilon if (robust_ctrl if robust is None else robust) else (0.0,) * 4
    c, s = abs(np.cos(sel.theta)), abs(np.sin(sel.theta))
    box = (c * eps[0] + s * eps[1], s * eps[0] + c * eps[1])
    return sel.theta, axes, box


def _draw_ellipses(env, draw, px, robust: bool | None) -> None:
    world = env.world
    for k, i in enumerate(world.cav_idx):
        if env.done[k] or world.crashed[i]:
            continue
        theta, axes, box = cav_ellipses(env, k, robust)
        centre = world.state[i, :2]
        for semi in axes:
            if box[0] > 0 or box[1] > 0:
                pts = ellipse_points(centre, theta, *semi, inflate=box)
                draw.polygon(px(pts), outline=ROBUST_C, width=1)
            draw.polygon(px(ellipse_points(centre, theta, *semi)), outline=ELL_C, width=2)


def write_gif(frames: list[np.ndarray], path: str, fps: float) -> None:
    """Write frames (each (H, W, 3) uint8) to an animated GIF."""
    import imageio.v3 as iio

    iio.imwrite(path, np.stack(frames), duration=1000.0 / fps, loop=0)
