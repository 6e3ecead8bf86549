"""Which models each of the paper's tables needs, and how its rows and columns read.

Models (:data:`VARIANTS`): the untrained baselines (constant velocity, CTRV), the plain MLP
(``architecture=mlp``), the learned HD-map baseline (``architecture=hdmap``) at three map
ranges, the trajectory-only BEVTraj (``model.use_bev=false``), BEVTraj itself
(the ``demo`` config: the tiny model) and its ablations, each a set of config overrides. Results
(:class:`Results`) hold, per model, the per-window evaluation (``paper`` protocol, the ego added as
a target) and the scene-level one (``scene`` / ``occupancy``) where a table needs it. Rows over
"other agents" use the ``others`` slice (the embedded world's own target selection includes the
ego, whose rows are Table XIII's). Every table renders to Markdown with the paper's columns.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from bevtraj.commands.demo import PAPER_COLUMNS
from bevtraj.conventions import SCENE_TAGS

WINDOW, SCENE, OCCUPANCY = "window", "scene", "occupancy"
MISSING = "n/a"


@dataclass(frozen=True)
class Variant:
    """One model of the tables.

    Attributes:
        key: Run folder name and results key.
        label: Row label.
        overrides: Config overrides on top of the budget (trained models).
        baseline: ``cv`` / ``ctrv`` for the untrained baselines (no training), else None.
    """

    key: str
    label: str
    overrides: tuple[str, ...] = ()
    baseline: str | None = None

    @property
    def trained(self) -> bool:
        return self.baseline is None


def _hdmap(range_m: int) -> tuple[str, ...]:
    """The HD-map baseline's overrides (no BEV to share, so no frame grouping)."""
    return ("architecture=hdmap", f"hdmap.map_range_m={range_m}", "data.group_by_frame=false")


VARIANTS: dict[str, Variant] = {
    v.key: v
    for v in (
        Variant("cv", "constant velocity", baseline="cv"),
        Variant("ctrv", "CTRV", baseline="ctrv"),
        Variant("mlp", "MLP", ("architecture=mlp",)),
        Variant("trajectory_only", "trajectory-only", ("model.use_bev=false",)),
        Variant("bevtraj", "BEVTraj"),
        Variant("no_pre_encoder", "BEVTraj, no Pre-Encoder", ("model.pre_encoder=false",)),
        Variant(  # no SGCP goals, so no speed-relative goal offsets either
            "no_sgcp", "BEVTraj, no SGCP", ("model.sgcp=false", "model.decoder.goal_offset=metres")
        ),
        Variant("modes_64", "BEVTraj, 64 modes", ("model.num_modes=64",)),
        Variant("ref_ego", "BEVTraj, ego-centric SGCP references", ("model.sgcp_reference=ego",)),
        Variant("ref_target", "BEVTraj, target-centric SGCP references", ("model.sgcp_reference=target",)),
        Variant("no_positional_keys", "BEVTraj, no positional keys", ("model.positional_keys=false",)),
        Variant("hdmap_30", "HD map (30 m)", _hdmap(30)),
        Variant("hdmap", "HD map (50 m)", _hdmap(50)),
        Variant("hdmap_100", "HD map (100 m)", _hdmap(100)),
    )
}
SCENE_COMPARED: tuple[str, ...] = ("cv", "ctrv", "mlp", "trajectory_only", "bevtraj")
"""The models of the scene-level comparison (Table X): those that predict every agent of a frame."""
COMPARED: tuple[str, ...] = ("cv", "ctrv", "mlp", "hdmap", "trajectory_only", "bevtraj")
"""The models of the per-window comparison tables: the baselines the project has (the learned HD-map
baseline with the paper's fair +-50 m map around the ego), then BEVTraj."""
MAP_RANGES: tuple[str, ...] = ("hdmap_30", "hdmap", "hdmap_100")
"""The HD-map baseline at the paper's three map ranges (Tables XI / XII)."""


@dataclass
class Results:
    """Evaluation results per model key: ``window`` (:func:`bevtraj.eval.evaluate.evaluate`),
    ``scene`` (:func:`bevtraj.eval.scene_eval.evaluate_scenes`), and ``num_modes``."""

    window: dict[str, dict[str, Any]] = field(default_factory=dict)
    scene: dict[str, dict[str, Any]] = field(default_factory=dict)
    num_modes: dict[str, int] = field(default_factory=dict)


Row = list[str]


@dataclass(frozen=True)
class TableSpec:
    """One table.

    Attributes:
        key: Its number in the paper (``I/II``, ``III``, ...).
        title: What it shows (the paper's caption, adapted to the embedded world).
        needs: Model key -> the evaluations it needs (``window``, ``scene``, ``occupancy``).
        header: Column names.
        rows: Results -> the rows (strings).
        note: Caveats printed under the table.
    """

    key: str
    title: str
    needs: dict[str, frozenset[str]]
    header: list[str]
    rows: Callable[[Results], list[Row]]
    note: str = ""


PAPER_HEADER = ["minADE5 ↓", "minADE10 ↓", "minFDE1 ↓", "minFDE10 ↓", "Miss Rate ↓"]
SCENE_COLUMNS = ("avgMinADE6", "avgMinFDE6", "ActorMR", "NodeCR", "ActorCR")


def fmt(value: object, digits: int = 4) -> str:
    """A metric cell: fixed digits, ``n/a`` when missing or not a number."""
    return f"{value:.{digits}f}" if isinstance(value, int | float) else MISSING


def paper_cells(part: dict[str, Any] | None) -> Row:
    """The paper's five columns of a per-window result part (``{"protocols": {"paper": ...}}``)."""
    metrics = (part or {}).get("protocols", {}).get("paper", {})
    return [fmt(metrics.get(c)) for c in PAPER_COLUMNS]


def window_part(results: Results, key: str, slice_name: str | None) -> dict[str, Any] | None:
    """The main result (``slice_name`` None) or one slice of a model's per-window evaluation."""
    res = results.window.get(key)
    if res is None:
        return None
    if slice_name is None:
        return res
    part = res.get("slices", {}).get(slice_name)
    return part if isinstance(part, dict) else None


def count(part: dict[str, Any] | None) -> str:
    return str(part.get("num_scored", 0)) if part else "0"


def _needs(keys: tuple[str, ...], *what: str) -> dict[str, frozenset[str]]:
    return {k: frozenset(what) for k in keys}


def _others(results: Results, keys: tuple[str, ...], label: Callable[[str], list[str]]) -> list[Row]:
    return [
        [*label(k), *paper_cells(window_part(results, k, "others")), count(window_part(results, k, "others"))]
        for k in keys
    ]


def _table_i(results: Results) -> list[Row]:
    return _others(results, COMPARED, lambda k: [VARIANTS[k].label])


def _table_iii(results: Results) -> list[Row]:
    rows = []
    for key in ("cv", "trajectory_only", "bevtraj"):
        occ = results.scene.get(key, {}).get("protocols", {}).get("occupancy", {})
        for view, name in (("gt_hist", "GT-hist"), ("perceived", "E2E")):
            iou = occ.get(view, {}).get("IoU")
            rows.append(
                [f"{VARIANTS[key].label} ({name})", fmt(100 * iou, 1) if iou is not None else MISSING]
            )
    return rows


def _table_iv(results: Results) -> list[Row]:
    rows = []
    for tag in SCENE_TAGS:
        for key in COMPARED:
            part = window_part(results, key, tag)
            rows.append([tag, VARIANTS[key].label, *paper_cells(part), count(part)])
    return rows


def _table_v(results: Results) -> list[Row]:
    flags = {"no_pre_encoder": ("X", "O"), "no_sgcp": ("O", "X"), "bevtraj": ("O", "O")}
    return _others(results, tuple(flags), lambda k: ["BEVTraj", *flags[k]])


def _table_vi(results: Results) -> list[Row]:
    def label(k: str) -> list[str]:
        k_modes = results.num_modes.get(k)
        return [f"{k_modes if k_modes is not None else '?'}{' (default)' if k == 'bevtraj' else ''}"]

    return _others(results, ("bevtraj", "modes_64"), label)


def _table_viii(results: Results) -> list[Row]:
    names = {"ref_ego": "ego-centric", "ref_target": "target-centric", "bevtraj": "ec & tc (default)"}
    return _others(results, tuple(names), lambda k: [names[k]])


def _table_ix(results: Results) -> list[Row]:
    return _others(results, ("no_positional_keys", "bevtraj"), lambda k: ["X" if k != "bevtraj" else "O"])


def _table_x(results: Results) -> list[Row]:
    rows = []
    for key in SCENE_COMPARED:
        scene = results.scene.get(key, {}).get("protocols", {}).get("scene", {})
        for worlds, name in (("independent", "before matching"), ("matched", "after matching")):
            metrics = scene.get(worlds, {})
            rows.append([VARIANTS[key].label, name, *[fmt(metrics.get(c)) for c in SCENE_COLUMNS]])
    return rows


def _table_xi(results: Results) -> list[Row]:
    return _others(results, (*MAP_RANGES, "bevtraj"), lambda k: [VARIANTS[k].label])


def _table_xiii(results: Results) -> list[Row]:
    return [
        [
            VARIANTS[k].label,
            *paper_cells(window_part(results, k, "ego")),
            count(window_part(results, k, "ego")),
        ]
        for k in COMPARED
    ]


TABLES: dict[str, TableSpec] = {
    t.key: t
    for t in (
        TableSpec(
            "I/II",
            "Trajectory prediction of the other agents on the held-out split (the structure of Tables I "
            "and II, with the baselines the project has in place of the map-based models)",
            _needs(COMPARED, WINDOW),
            ["Method", *PAPER_HEADER, "windows"],
            _table_i,
        ),
        TableSpec(
            "III",
            "Future occupancy over 100 x 100 m (IoU in %, horizons 0.5 .. 2.0 s pooled) from the "
            "multi-agent predictions, with ground-truth histories (GT-hist) and tracked ones (E2E)",
            _needs(("cv", "trajectory_only", "bevtraj"), OCCUPANCY),
            ["Method", "IoU ↑"],
            _table_iii,
            "E2E: histories from the embedded world's tracking-error model "
            "(bevtraj.sim.tracking, default parameters, seeded).",
        ),
        TableSpec(
            "IV",
            "Scenario-wise performance per condition of the held-out split (rain, night, "
            "construction, heavy_traffic)",
            _needs(COMPARED, WINDOW),
            ["Condition", "Method", *PAPER_HEADER[:4], "Miss Rate10 ↓", "windows"],
            _table_iv,
            "Every scored window of the condition's scenes (the ego included). A condition absent "
            "from the split shows n/a.",
        ),
        TableSpec(
            "V",
            "Ablation of the Pre-Encoder and SGCP",
            _needs(("no_pre_encoder", "no_sgcp", "bevtraj"), WINDOW),
            ["Method", "Pre-Encoder", "SGCP", *PAPER_HEADER, "windows"],
            _table_v,
            "The paper's MTR rows (its Pre-Encoder and SGCP in an HD-map model) have no counterpart "
            "here: the project's HD-map baseline (Tables I/II, XI/XII) is a compact vector-map "
            "transformer, not MTR.",
        ),
        TableSpec(
            "VI",
            "Ablation of the number of prediction modes",
            _needs(("bevtraj", "modes_64"), WINDOW),
            ["Num Modes", *PAPER_HEADER, "windows"],
            _table_vi,
            "The tiny model's default is K = 6 (the paper's 10): its '10' columns are over its 6 modes.",
        ),
        TableSpec(
            "VIII",
            "Coordinate systems of the decoder-side reference points in SGCP",
            _needs(("ref_ego", "ref_target", "bevtraj"), WINDOW),
            ["Configuration", *PAPER_HEADER, "windows"],
            _table_viii,
            "The paper's 'baseline' row (SGCP before its revision) has no counterpart here.",
        ),
        TableSpec(
            "IX",
            "Explicit positional keys in the ITP / ITR deformable attention",
            _needs(("no_positional_keys", "bevtraj"), WINDOW),
            ["Pos Key", *PAPER_HEADER, "windows"],
            _table_ix,
        ),
        TableSpec(
            "X",
            "Multi-world (S = 6) scene-level prediction, every agent of each frame, before and after "
            "the paper's matching",
            _needs(SCENE_COMPARED, SCENE),
            ["Model", "Worlds", "AvgMinADE6 ↓", "AvgMinFDE6 ↓", "ActorMR ↓", "NodeCR ↓", "ActorCR ↓"],
            _table_x,
            "Single-mode predictors (constant velocity, CTRV) repeat their one mode in every world.",
        ),
        TableSpec(
            "XI/XII",
            "The HD-map baseline with its map restricted to 30, 50 and 100 m around the ego, beside "
            "BEVTraj (no map)",
            _needs((*MAP_RANGES, "bevtraj"), WINDOW),
            ["Method", *PAPER_HEADER, "windows"],
            _table_xi,
            "One model per range, trained and scored with that range (bevtraj.baselines.hdmap, "
            "key hdmap.map_range_m); the paper's Tables XI / XII compare AutoBots, MTR, Wayformer "
            "and DeMo this way on nuScenes and Argoverse 2.",
        ),
        TableSpec(
            "XIII",
            "Ego-vehicle trajectory prediction",
            _needs(COMPARED, WINDOW),
            ["Method", *PAPER_HEADER, "windows"],
            _table_xiii,
        ),
    )
}
"""The tables ``bevtraj tables`` writes, by the paper's numbering (VII: benchmarks/decoder_runtime.py)."""


def required(tables: list[str]) -> dict[str, set[str]]:
    """Model key -> the union of evaluations the chosen tables need."""
    out: dict[str, set[str]] = {}
    for key in tables:
        for model, what in TABLES[key].needs.items():
            out.setdefault(model, set()).update(what)
    return out


def render(spec: TableSpec, results: Results, provenance: str) -> str:
    """The table as Markdown: heading, provenance line (command, budget, seed), table, note."""
    lines = [f"### Table {spec.key}: {spec.title}", "", provenance, ""]
    lines.append("| " + " | ".join(spec.header) + " |")
    lines.append("|" + "|".join("---" if i == 0 else "---:" for i in range(len(spec.header))) + "|")
    lines += ["| " + " | ".join(row) + " |" for row in spec.rows(results)]
    if spec.note:
        lines += ["", spec.note]
    return "\n".join(lines)
