"""Headless rendering of an environment to an RGB array (Pillow), and GIF writing (imageio).

A frame has three parts. On top, a caption: scenario, the ``caption`` text (method or policy and
controller, noise, seed; :func:`safe_rmm.eval.render.play_frames` passes it), the time, and
COLLISION once a vehicle has crashed. In the middle the scene: the road (lane surfaces, centre
lines, stop lines in their signal colour), the true vehicles with their ids (CAVs green ``C0``..,
HDVs red ``H0``..; a crashed one keeps its colour under a black cross inside an orange ring), the
*observing* CAV (the first one still driving, ringed in yellow) and every other vehicle as that
CAV perceives it (yellow outlines), so a reader sees how wrong its view is, and
(``ellipses=True``) the safety ellipses of the CAVs still driving. At the bottom, a legend.

Ellipses, as in the paper's Figs. 1 and 4: the zero level set of the barrier of
:mod:`safe_rmm.control.barrier`, centred on the CAV, axes along / across its lane's heading at
the CAV (the controller's frame), semi-axes ``a (v + v0)`` and ``b (v + v0)``, one per neighbour
case the MPC-CBF constrains the CAV by this tick (:func:`safe_rmm.control.neighbours.select` on
the CAV's perceived state; with none, the preceding-vehicle case (i)). Another vehicle's centre
inside an ellipse means a negative barrier. An ellipse is *binding* when a constrained
neighbour's perceived centre is within ``BINDING`` times its size (``X^2/a^2 + Y^2/b^2 <
BINDING^2``): drawn bold (cyan); the others thin and faint, so they do not hide the scene. For a
robust controller (epsilon > 0) the worst-case set is drawn too (light cyan, faint unless
binding): the ellipse grown by the epsilon box, i.e. where a *perceived* centre makes the robust
barrier negative. The highway window is tall and wide enough for the ellipses at the speed limit.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from safe_rmm.env.render_style import (  # noqa: F401  (re-exported: the colours of a frame)
    BG,
    BINDING,
    CAPTION_PX,
    CAV_C,
    CRASH_C,
    ELL_C,
    ELL_FAINT,
    HDV_C,
    LINE,
    PERC_C,
    ROAD,
    ROBUST_C,
    ROBUST_FAINT,
)


def _box(x, y, psi, length, width):
    c, s = np.cos(psi), np.sin(psi)
    hl, hw = length / 2, width / 2
    return [
        (x + a * hl * c - b * hw * s, y + a * hl * s + b * hw * c)
        for a, b in ((1, 1), (1, -1), (-1, -1), (-1, 1))
    ]


def _view(env) -> tuple[float, float, float, float]:
    """World window (xmin, xmax, ymin, ymax) [m]: the whole road, or around the CAVs; the same
    size in every frame of an episode (a GIF's frames share one shape)."""
    xmin, xmax, ymin, ymax = env.world.road.bounds(8.0)
    if env.layout.signal is not None:  # intersection: the box and the last 40 m of each arm
        half = env.cfg.scenario.half_box + 40.0
        return -half, half, -half, half
    long_reach, lat_reach = _ellipse_reach(env)
    if xmax - xmin > 200:  # long highway: follow the CAVs, their ellipses inside the window
        width = 150.0 + 2 * long_reach
        xs = env.world.state[env.world.cav_idx, 0]
        cx = 0.5 * (float(xs.min()) + float(xs.max())) + 15.0
        xmin, xmax = cx - width / 2, cx + width / 2
    cy, half = 0.5 * (ymin + ymax), max(0.125 * (xmax - xmin), 0.5 * (ymax - ymin))
    half = max(half, lat_reach + 2.0)
    return xmin, xmax, cy - half, cy + half


def _ellipse_reach(env) -> tuple[float, float]:
    """Largest (longitudinal, lateral) extent [m] of a CAV's ellipse at the road's speed limit,
    epsilon box included: the margins that keep them in the picture."""
    bc = env.cfg.barrier
    v = max(lane.speed_limit for lane in env.world.road.lanes)
    cases = (bc.preceding, bc.lane_change, bc.crossing)
    eps = max(bc.epsilon[:2])
    return (max(c.a * (v + c.v0) for c in cases) + eps, max(c.b * (v + c.v0) for c in cases) + eps)


def render_frame(
    env, width_px: int = 640, ellipses: bool = True, robust: bool | None = None, caption: str = ""
) -> np.ndarray:
    """RGB frame of the current state, shape (H, W, 3) uint8 (caption, scene, legend).

    ``ellipses``: draw the CAVs' safety ellipses; ``robust``: also their epsilon-inflated
    worst-case set (default: when the controller is a robust MPC-CBF); ``caption``: what is
    shown (method or policy, controller, noise, seed), after the scenario name.
    """
    from safe_rmm.env.render_legend import draw_caption, legend_strip

    world = env.world
    xmin, xmax, ymin, ymax = _view(env)
    scale = width_px / (xmax - xmin)
    height_px = int(round((ymax - ymin) * scale))
    img = Image.new("RGB", (width_px, height_px), BG)
    draw = ImageDraw.Draw(img)

    def px(pts):
        return [((x - xmin) * scale, (ymax - y) * scale) for x, y in pts]

    _draw_road(env, draw, px, scale)
    if ellipses:
        _draw_ellipses(env, draw, px, robust)
    observer = _draw_perceived(env, draw, px)
    _draw_vehicles(env, draw, px, scale, observer)
    legend = legend_strip(width_px, ellipses, env.noise_name != "none")
    out = Image.new("RGB", (width_px, CAPTION_PX + height_px + legend.height), (25, 25, 25))
    out.paste(img, (0, CAPTION_PX))
    out.paste(legend, (0, CAPTION_PX + height_px))
    draw_caption(ImageDraw.Draw(out), width_px, env, caption, bool(world.crashed.any()))
    return np.asarray(out)


def _draw_road(env, draw, px, scale: float) -> None:
    world = env.world
    for lane in world.road.lanes:
        draw.line(px(lane.points), fill=ROAD, width=max(1, int(lane.width * scale)))
    for lane in world.road.lanes:
        draw.line(px(lane.points), fill=LINE, width=1)
    sig = env.layout.signal
    if sig is not None:
        for lane_id, colour in [(g, (60, 230, 60)) for g in sig.green] + [
            (r, (240, 40, 40)) for r in sig.red
        ]:
            lane = world.road.lanes[lane_id]
            s = sig.stop_s[lane_id]
            ends = [lane.position(s, -lane.width / 2), lane.position(s, lane.width / 2)]
            draw.line(px(ends), fill=colour, width=3)


def _draw_vehicles(env, draw, px, scale: float, observer: int | None) -> None:
    """True vehicles with ids; crashed ones crossed out and ringed; the observer ringed."""
    world = env.world
    cav_pos = {int(i): k for k, i in enumerate(world.cav_idx)}
    hdv_no = {int(j): n for n, j in enumerate(i for i in range(world.n) if i not in cav_pos)}
    for i in range(world.n):
        x, y, psi = world.state[i, :3]
        corners = px(_box(x, y, psi, world.length[i], world.width[i]))
        draw.polygon(corners, fill=CAV_C if i in cav_pos else HDV_C)
        (cx, cy), r = px([(x, y)])[0], 0.6 * world.length[i] * scale
        if world.crashed[i]:
            draw.line([corners[0], corners[2]], fill=(0, 0, 0), width=3)
            draw.line([corners[1], corners[3]], fill=(0, 0, 0), width=3)
            draw.ellipse(
                [cx - 1.6 * r, cy - 1.6 * r, cx + 1.6 * r, cy + 1.6 * r], outline=CRASH_C, width=3
            )
        if observer is not None and i == observer:
            draw.ellipse([cx - r, cy - r, cx + r, cy + r], outline=PERC_C, width=2)
        label = f"C{cav_pos[i]}" if i in cav_pos else f"H{hdv_no[i]}"
        draw.text(
            (cx + 0.55 * r, cy - 0.55 * r - 10),
            label,
            fill=(255, 255, 255),
            stroke_width=1,
            stroke_fill=(0, 0, 0),
        )


def _draw_perceived(env, draw, px) -> int | None:
    """Outline every other vehicle where the first CAV still driving perceives it; returns that
    CAV's world index (None when every CAV is done or there is no perception error)."""
    world = env.world
    active = [k for k in range(len(world.cav_idx)) if not env.done[k]]
    if not active or not np.any(env.error):
        return None
    k = active[0]
    for j in range(world.n):
        if j == world.cav_idx[k]:
            continue
        x, y, vx, vy = env.perceived[k, j]
        psi = np.arctan2(vy, vx) if np.hypot(vx, vy) > 0.5 else world.state[j, 2]
        draw.polygon(px(_box(x, y, psi, world.length[j], world.width[j])), outline=PERC_C, width=2)
    return int(world.cav_idx[k])


def ellipse_points(
    centre,
    theta: float,
    semi_long: float,
    semi_lat: float,
    inflate: tuple[float, float] = (0.0, 0.0),
    n: int = 64,
) -> np.ndarray:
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


def cav_ellipses(env, k: int, robust: bool | None = None, with_binding: bool = False):
    """(theta, [(semi_long, semi_lat)] per active case, epsilon box (long, lat)) of CAV ``k``,
    and with ``with_binding`` whether each ellipse is binding (a constrained neighbour's
    perceived centre within ``BINDING`` times it; module doc).

    Neighbour selection as the MPC-CBF makes it (perceived state, commit bits, lane change under
    way); see the module doc. Semi-axes and box in [m], theta in [rad]. The box is the barrier's
    epsilon in the frame when ``robust`` (default: the controller is a robust MPC-CBF), else 0.
    """
    from safe_rmm.control.barrier_config import BarrierConfig
    from safe_rmm.control.commitment import committed_lanes
    from safe_rmm.control.neighbours import select
    from safe_rmm.control.selection_inputs import ON_CENTRE, EgoView, Seen, SelectContext

    world = env.world
    ctrl = getattr(env, "controller", None)
    bc = getattr(ctrl, "barrier", None)
    if not isinstance(bc, BarrierConfig):
        bc = env.cfg.barrier
    robust_ctrl = bool(getattr(getattr(ctrl, "cfg", None), "robust", False)) and hasattr(
        ctrl, "barrier"
    )
    sel_cfg = bc if robust_ctrl else bc.model_copy(update={"epsilon": (0.0, 0.0, 0.0, 0.0)})
    i = int(world.cav_idx[k])
    commits = {
        int(j): committed_lanes(
            world.road,
            int(world.lane[j]),
            float(world.s[j]),
            float(world.state[j, 3]),
            bc,
            world.vehicle,
        )
        for j in world.cav_idx
    }
    changing = bool(env.planner.changing[k]) or abs(float(world.d[i])) > ON_CENTRE
    sel = select(
        EgoView(
            world.state[i], i, int(world.lane[i]), float(world.s[i]), float(world.d[i]), changing
        ),
        Seen(env.perceived[k], world.kind, commits),
        SelectContext(world.road, sel_cfg, world.vehicle),
    )
    v = max(float(world.state[i, 3]), 0.0)
    axes, binding = [], []
    for nb in sel.neighbours or []:
        scale = (nb.fixed_speed if nb.fixed_speed >= 0 else v) + nb.params.v0
        ax = (nb.params.a * scale, nb.params.b * scale)
        fx, fy = sel.frame(np.asarray(nb.z[:2], float))
        hot = (fx / ax[0]) ** 2 + (fy / ax[1]) ** 2 < BINDING**2
        if ax not in axes:
            axes.append(ax)
            binding.append(hot)
        elif hot:
            binding[axes.index(ax)] = True
    if not axes:
        p = bc.preceding
        axes.append((p.a * (v + p.v0), p.b * (v + p.v0)))
        binding.append(False)
    eps = bc.epsilon if (robust_ctrl if robust is None else robust) else (0.0,) * 4
    c, s = abs(np.cos(sel.theta)), abs(np.sin(sel.theta))
    box = (c * eps[0] + s * eps[1], s * eps[0] + c * eps[1])
    return (sel.theta, axes, box, binding) if with_binding else (sel.theta, axes, box)


def _draw_ellipses(env, draw, px, robust: bool | None) -> None:
    """Faint ellipses first, binding ones on top (module doc)."""
    world, bold = env.world, []
    for k, i in enumerate(world.cav_idx):
        if env.done[k] or world.crashed[i]:
            continue
        theta, axes, box, binding = cav_ellipses(env, k, robust, with_binding=True)
        centre = world.state[i, :2]
        for semi, hot in zip(axes, binding, strict=True):
            if hot:
                bold.append((centre, theta, semi, box))
            else:
                _ellipse(draw, px, centre, theta, semi, box, ELL_FAINT, ROBUST_FAINT, 1)
    for centre, theta, semi, box in bold:
        _ellipse(draw, px, centre, theta, semi, box, ELL_C, ROBUST_C, 2)


def _ellipse(draw, px, centre, theta, semi, box, colour, robust_colour, width: int) -> None:
    if box[0] > 0 or box[1] > 0:
        pts = ellipse_points(centre, theta, *semi, inflate=box)
        draw.polygon(px(pts), outline=robust_colour, width=1)
    draw.polygon(px(ellipse_points(centre, theta, *semi)), outline=colour, width=width)


def write_gif(frames: list[np.ndarray], path: str, fps: float) -> None:
    """Write frames (each (H, W, 3) uint8) to an animated GIF."""
    import imageio.v3 as iio

    iio.imwrite(path, np.stack(frames), duration=1000.0 / fps, loop=0)
