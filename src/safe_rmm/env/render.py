"""Headless rendering of an environment to an RGB array (Pillow), and GIF writing (imageio).

Drawn: the road (lane surfaces, centre lines, stop lines in their signal colour), the true
vehicles (CAVs green, HDVs red, crashed ones outlined in black), and the perceived position of
every other vehicle as seen by the first CAV still driving (yellow outlines), so a reader sees
how wrong the CAV's view is.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

BG, ROAD, LINE = (94, 140, 84), (70, 70, 74), (200, 200, 200)
CAV_C, HDV_C, PERC_C = (40, 200, 90), (220, 50, 50), (250, 220, 40)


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


def render_frame(env, width_px: int = 640) -> np.ndarray:
    """RGB frame of the current state, shape (H, W, 3) uint8."""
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


def write_gif(frames: list[np.ndarray], path: str, fps: float) -> None:
    """Write frames (each (H, W, 3) uint8) to an animated GIF."""
    import imageio.v3 as iio

    iio.imwrite(path, np.stack(frames), duration=1000.0 / fps, loop=0)
