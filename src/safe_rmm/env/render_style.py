"""Colours and sizes of a rendered frame (shared by :mod:`~safe_rmm.env.render` and its
legend, :mod:`~safe_rmm.env.render_legend`)."""

BG, ROAD, LINE = (94, 140, 84), (70, 70, 74), (200, 200, 200)
CAV_C, HDV_C, PERC_C = (40, 200, 90), (220, 50, 50), (250, 220, 40)
ELL_C, ROBUST_C = (0, 200, 255), (150, 230, 255)  # binding ellipses (bold)
ELL_FAINT, ROBUST_FAINT = (60, 130, 150), (105, 140, 150)  # the others (thin, muted)
CRASH_C = (255, 140, 0)
BINDING = 1.5  # an ellipse is bold when a constrained centre is within 1.5 x its size
CAPTION_PX = 16  # caption bar above the scene [px]
