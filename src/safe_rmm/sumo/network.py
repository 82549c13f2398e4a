"""SUMO networks generated from our road description, built by ``netconvert`` and cached.

From a scenario's :class:`~safe_rmm.scenarios.Layout` this writes SUMO's plain-XML inputs (nodes,
edges, connections and, for the intersection, a traffic-light program), runs ``netconvert`` from
the ``eclipse-sumo`` wheel, and caches the ``.net.xml`` in ``<cache>/<hash>/`` where the hash
covers those inputs (a function of the scenario config), the options and the SUMO version.

The geometry is ours: SUMO lanes are centred on our lane centre lines (coordinates kept as they
are, ``--offset.disable-normalization``), the intersection's junction is our box (a custom
junction shape) and its internal lanes follow our movements' centre lines (connection shapes).
Exit edges run ``exit_extension`` metres beyond ours, so that no vehicle reaches the end of its
SUMO route (where SUMO would remove it) during an episode.

* Highway: one edge ``hw`` of ``n_lanes`` lanes; our lane i is SUMO lane i (0 rightmost in both).
* Intersection: per arm an edge ``{arm}_in`` (our approach, ending at the box) and ``{arm}_out``;
  our approach lane i (0 innermost) is SUMO lane ``n - 1 - i`` (SUMO's lane 0 is the rightmost).
  The signal is a static program whose first phase is our fixed phase (green for
  ``Signal.green``, ``g`` = yield for left turns, red for ``Signal.red``) and lasts far longer
  than any episode.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from safe_rmm.scenarios import Layout
from safe_rmm.scenarios.intersection import ARMS, _rot

TLS_ID = "C"
PHASE_S = 1e6  # [s] duration of the signal's (fixed) phases
EXIT_TURNS = {"straight": 2, "left": 3, "right": 1}  # exit arm = ARMS[(k + turns) % 4]
NETCONVERT_OPTIONS = (
    "--offset.disable-normalization",
    "true",
    "--no-turnarounds",
    "true",
    "--xml-validation",
    "never",
)


@dataclass(frozen=True)
class Route:
    """The SUMO route of one of our lanes: ``edges``, and the SUMO lane index on the first one."""

    id: str
    edges: tuple[str, ...]
    lane_index: int


@dataclass(frozen=True)
class SumoNetwork:
    """A built network: the ``.net.xml`` and the SUMO route of each of our lanes (by lane id)."""

    net_file: Path
    routes: tuple[Route, ...]
    tls: str | None

    def lane_of(self, route: str, lane_index: int) -> int | None:
        """Our lane of SUMO lane ``lane_index`` on the first edge of ``route`` (None: not ours)."""
        for lane, r in enumerate(self.routes):
            if r.id == route and r.lane_index == lane_index:
                return lane
        return None


@dataclass(frozen=True)
class PlainNet:
    """SUMO plain-XML texts, by file suffix (``nod``, ``edg``, ``con``, ``tll``), and routes."""

    files: dict[str, str]
    routes: tuple[Route, ...]


def _pt(p) -> str:
    return f"{p[0]:.4f},{p[1]:.4f}"


def _xml(root: str, rows: list[str]) -> str:
    return f"<{root}>\n" + "".join(f"    {r}\n" for r in rows) + f"</{root}>\n"


def highway_plain(cfg, ext: float) -> PlainNet:
    """One straight edge carrying all lanes: lane i centred at y = i * lane_width."""
    x0, x1 = -50.0, cfg.length + ext  # our lanes start at x = -50 (s = x + 50)
    y = 0.5 * (cfg.n_lanes - 1) * cfg.lane_width
    nodes = [
        f'<node id="hw0" x="{x0:.4f}" y="{y:.4f}"/>',
        f'<node id="hw1" x="{x1:.4f}" y="{y:.4f}"/>',
    ]
    edges = [
        f'<edge id="hw" from="hw0" to="hw1" numLanes="{cfg.n_lanes}" '
        f'width="{cfg.lane_width}" speed="{cfg.speed_limit}" spreadType="center"/>'
    ]
    routes = tuple(Route("hw", ("hw",), i) for i in range(cfg.n_lanes))
    return PlainNet({"nod": _xml("nodes", nodes), "edg": _xml("edges", edges)}, routes)


def _link_state(lane: int, move: str, layout: Layout) -> str:
    if lane in layout.signal.red:
        return "r"
    return "g" if move == "left" else "G"


def intersection_plain(cfg, layout: Layout, ext: float) -> PlainNet:
    """Four two-way arms into a signalised junction whose shape is our box."""
    h, n, w = cfg.half_box, cfg.lanes_per_direction, cfg.lane_width
    box = [(h, -h), (h, h), (-h, h), (-h, -h)]
    nodes = [
        f'<node id="{TLS_ID}" x="0" y="0" type="traffic_light" tl="{TLS_ID}" '
        f'shape="{" ".join(_pt(p) for p in box)}"/>'
    ]
    edges = []
    for k, arm in enumerate(ARMS):  # the arm's centre line is the line x = 0 of its frame
        far_in = _rot(np.array([[0.0, -(h + cfg.arm_length)]]), k)[0]
        far_out = _rot(np.array([[0.0, -(h + cfg.exit_length + ext)]]), k)[0]
        nodes += [
            f'<node id="{arm}i" x="{far_in[0]:.4f}" y="{far_in[1]:.4f}"/>',
            f'<node id="{arm}o" x="{far_out[0]:.4f}" y="{far_out[1]:.4f}"/>',
        ]
        for name, a, b in ((f"{arm}_in", f"{arm}i", TLS_ID), (f"{arm}_out", TLS_ID, f"{arm}o")):
            edges.append(
                f'<edge id="{name}" from="{a}" to="{b}" numLanes="{n}" width="{w}" '
                f'speed="{cfg.speed_limit}"/>'
            )  # lanes spread right of the centre line
    cons, tl_links = [], []
    states, routes = [""] * len(layout.road.lanes), [None] * len(layout.road.lanes)
    for (arm, i, move), lane in layout.index.items():  # signal link index = our lane id
        out = ARMS[(ARMS.index(arm) + EXIT_TURNS[move]) % 4]
        pts = layout.road.lanes[lane].points
        inside = pts[(np.abs(pts[:, 0]) <= h + 1e-6) & (np.abs(pts[:, 1]) <= h + 1e-6)]
        link = f'from="{arm}_in" to="{out}_out" fromLane="{n - 1 - i}" toLane="{n - 1 - i}"'
        cons.append(f'<connection {link} shape="{" ".join(_pt(p) for p in inside)}"/>')
        tl_links.append(f'<connection {link} tl="{TLS_ID}" linkIndex="{lane}"/>')
        states[lane] = _link_state(lane, move, layout)
        routes[lane] = Route(f"{arm}_{move}", (f"{arm}_in", f"{out}_out"), n - 1 - i)
    ours = "".join(states)
    swapped = ours.replace("r", "x").replace("G", "r").replace("g", "r").replace("x", "G")
    phases = [
        (PHASE_S, ours),
        (3.0, ours.replace("G", "y").replace("g", "y")),
        (PHASE_S, swapped),
        (3.0, swapped.replace("G", "y")),
    ]
    tll = (
        [f'<tlLogic id="{TLS_ID}" type="static" programID="safe_rmm" offset="0">']
        + [f'    <phase duration="{d:g}" state="{s}"/>' for d, s in phases]
        + ["</tlLogic>", *tl_links]
    )
    files = {
        "nod": _xml("nodes", nodes),
        "edg": _xml("edges", edges),
        "con": _xml("connections", cons),
        "tll": _xml("tlLogics", tll),
    }
    return PlainNet(files, tuple(routes))


def plain_network(scenario_cfg, layout: Layout, ext: float) -> PlainNet:
    """The plain-XML network of a scenario (``ext``: exit extension [m])."""
    if scenario_cfg.name == "highway":
        return highway_plain(scenario_cfg, ext)
    if scenario_cfg.name == "intersection":
        return intersection_plain(scenario_cfg, layout, ext)
    raise ValueError(f"no SUMO network for scenario {scenario_cfg.name!r}")


def sumo_home() -> Path:
    """The SUMO installation of the ``eclipse-sumo`` wheel (its ``bin/`` has netconvert, sumo)."""
    import sumo

    return Path(sumo.SUMO_HOME)


def cache_root(cache_dir: str | None) -> Path:
    """``cache_dir`` or ``$XDG_CACHE_HOME/safe-rmm/sumo`` (``~/.cache/...`` by default)."""
    if cache_dir:
        return Path(cache_dir)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "safe-rmm" / "sumo"


def content_key(files: dict[str, str], *extra: str) -> str:
    """A short sha256 over file texts and extra strings (options, versions)."""
    h = hashlib.sha256()
    for name in sorted(files):
        h.update(name.encode() + b"\0" + files[name].encode() + b"\0")
    for e in extra:
        h.update(e.encode() + b"\0")
    return h.hexdigest()[:16]


def cached_files(root: Path, key: str, files: dict[str, str], build=None) -> Path:
    """The folder ``root/key`` holding ``files`` (name -> text), plus what ``build(tmp_dir)``
    makes there; written once, atomically (a concurrent writer of the same key is harmless)."""
    final = root / key
    if final.is_dir():
        return final
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{key}-", dir=root))
    try:
        for name, text in files.items():
            (tmp / name).write_text(text)
        if build is not None:
            build(tmp)
        try:
            tmp.rename(final)
        except OSError:
            if not final.is_dir():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return final


def _netconvert(folder: Path, suffixes: list[str]) -> None:
    flags = {
        "nod": "--node-files",
        "edg": "--edge-files",
        "con": "--connection-files",
        "tll": "--tllogic-files",
    }
    cmd = [str(sumo_home() / "bin" / "netconvert")]
    for suf in suffixes:
        cmd += [flags[suf], str(folder / f"plain.{suf}.xml")]
    cmd += ["-o", str(folder / "net.net.xml"), *NETCONVERT_OPTIONS]
    env = dict(os.environ, SUMO_HOME=str(sumo_home()))
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    if done.returncode != 0 or not (folder / "net.net.xml").is_file():
        raise RuntimeError(f"netconvert failed ({done.returncode}):\n{done.stderr[-2000:]}")


@functools.lru_cache(maxsize=16)
def build_network(scenario_cfg, exit_extension: float, cache_dir: str | None = None) -> SumoNetwork:
    """The SUMO network of a scenario config, from the cache or freshly built by netconvert."""
    from safe_rmm.scenarios import SCENARIOS

    layout = SCENARIOS[scenario_cfg.name].layout(scenario_cfg)
    plain = plain_network(scenario_cfg, layout, exit_extension)
    files = {f"plain.{suf}.xml": text for suf, text in plain.files.items()}
    key = content_key(files, *NETCONVERT_OPTIONS, metadata.version("eclipse-sumo"))
    folder = cached_files(
        cache_root(cache_dir), key, files, lambda tmp: _netconvert(tmp, list(plain.files))
    )
    return SumoNetwork(
        folder / "net.net.xml",
        plain.routes,
        TLS_ID if scenario_cfg.name == "intersection" else None,
    )
