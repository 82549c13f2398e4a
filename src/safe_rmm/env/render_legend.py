"""The caption bar and the legend strip of a rendered frame (:mod:`safe_rmm.env.render`)."""

from __future__ import annotations

from PIL import Image, ImageDraw

from safe_rmm.env import render_style as r

TEXT = (235, 235, 235)


def draw_caption(draw: ImageDraw.ImageDraw, width: int, env, caption: str, collided: bool) -> None:
    """Top bar: ``scenario | caption | t = ... s`` and, once someone crashed, COLLISION."""
    parts = [
        env.cfg.scenario.name,
        caption or f"noise {env.noise_name}",
        f"t = {env.world.time:5.2f} s",
    ]
    draw.text((6, 3), "  |  ".join(p for p in parts if p), fill=TEXT)
    if collided:  # an orange badge on the right
        draw.rectangle([width - 76, 1, width - 4, r.CAPTION_PX - 2], fill=r.CRASH_C)
        draw.text((width - 70, 3), "COLLISION", fill=(0, 0, 0))


def _items(ellipses: bool, noisy: bool) -> list[tuple[str, str]]:
    items = [("cav", "CAV (C0..)"), ("hdv", "HDV (H0..)"), ("crash", "crashed")]
    if noisy:
        items.append(("perceived", "others as the yellow-ringed CAV perceives them"))
    if ellipses:
        items += [
            ("ellipse", "safety ellipse (bold: binding)"),
            ("robust", "worst case over the error box"),
        ]
    return items


def legend_strip(width_px: int, ellipses: bool, noisy: bool) -> Image.Image:
    """The legend, wrapped onto as many 16 px rows as the width needs; ``noisy``: the noise
    model is not ``none`` (fixed per episode, so every frame keeps one shape)."""
    items = _items(ellipses, noisy)
    probe = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    rows, row, x = [], [], 6
    for kind, text in items:
        w = 22 + int(probe.textlength(text)) + 14
        if row and x + w > width_px:
            rows.append(row)
            row, x = [], 6
        row.append((x, kind, text))
        x += w
    rows.append(row)
    img = Image.new("RGB", (width_px, 16 * len(rows) + 4), (25, 25, 25))
    draw = ImageDraw.Draw(img)
    for n, items_row in enumerate(rows):
        y = 4 + 16 * n
        for x0, kind, text in items_row:
            _swatch(draw, kind, x0, y)
            draw.text((x0 + 22, y), text, fill=TEXT)
    return img


def _swatch(draw: ImageDraw.ImageDraw, kind: str, x: int, y: int) -> None:
    box = [x, y + 2, x + 16, y + 10]
    if kind in ("cav", "hdv"):
        draw.rectangle(box, fill=r.CAV_C if kind == "cav" else r.HDV_C)
    elif kind == "crash":
        draw.rectangle(box, fill=r.CAV_C)
        draw.line([box[0], box[1], box[2], box[3]], fill=(0, 0, 0), width=2)
        draw.line([box[0], box[3], box[2], box[1]], fill=(0, 0, 0), width=2)
        draw.ellipse([x - 2, y - 1, x + 18, y + 13], outline=r.CRASH_C, width=2)
    elif kind == "perceived":
        draw.rectangle(box, outline=r.PERC_C, width=2)
    elif kind == "ellipse":
        draw.ellipse([x, y, x + 16, y + 12], outline=r.ELL_C, width=2)
    else:
        draw.ellipse([x, y, x + 16, y + 12], outline=r.ROBUST_C, width=1)
