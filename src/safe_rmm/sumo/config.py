"""Options of the SUMO backend: ``env.sumo`` of the run configuration (``env.backend = "sumo"``)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from safe_rmm.config import Frozen


class SumoConfig(Frozen):
    """Options of the SUMO co-simulation backend (SUMO itself steps at ``env.control_period``)."""

    car_following: Literal["IDM", "Krauss"] = Field(
        "IDM",
        description="SUMO car-following model of the HDVs (IDM takes the drivers section's "
        "IDM parameters; Krauss its a_max, b, headway and s0)",
    )
    sigma: float = Field(0.0, ge=0, le=1, description="Krauss driver imperfection (0: none)")
    exit_extension: float = Field(
        500.0,
        ge=50.0,
        description="SUMO exit lanes run this far beyond ours [m], so that no "
        "vehicle reaches the end of its SUMO route (where SUMO would remove it) in an episode",
    )
    cache_dir: str | None = Field(
        None, description="network cache folder (default: $XDG_CACHE_HOME/safe-rmm/sumo)"
    )
    warnings: bool = Field(False, description="let SUMO print its warnings")
