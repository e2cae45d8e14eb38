"""The names, units and metadata block of every output: `solve --json`, `reproduce`'s
`results.json`, a sweep's CSV and JSON, and the column headers of the text tables.

Every writer builds its records here, so a name is spelled in one place. The JSON Schema
of these outputs is published as `docs/schema.json` (tests check the outputs against it);
`docs/outputs.md` describes it, and what changed from the names written before it
(`tf`, `qf`, `qf_0`, ...; a sweep's rows in those names are read back by `upgrade_row`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

SCHEMA_VERSION = 2
"""The version of the output schema (1: the unversioned names `tf`, `qf`, `qf_0`, ...)."""

FINAL_TIME = "t_f"
COST = "cost"
CONFIGURATION = "q_f"
UNKNOWNS = "w"

# The columns of a sweep row, in order, between the parameter and the configuration.
ROW_FIELDS = ("rank", FINAL_TIME, COST, "count", "kind", "residual")


def column(name: str, unit: str | None) -> str:
    """A column header: `name [unit]`, or the name alone when it has no unit.

    **Arguments:**

    - `name`: a schema name, e.g. "t_f".
    - `unit`: its unit, e.g. "s", or None / "".

    **Returns:** the header text, e.g. "t_f [s]".
    """
    return f"{name} [{unit}]" if unit else name


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def problem_metadata(
    problem,
    *,
    anchors: int,
    anchor_box: dict | None = None,
    homotopy: str | None = None,
    scaled: bool | None = None,
) -> dict[str, Any]:
    """The part of the metadata block a solve knows of itself.

    **Arguments:**

    - `problem`: the `AbstractProblem` solved (its names and `units`).
    - `anchors`: how many anchors were tracked.
    - `anchor_box`: `anchor_box_record(...)`, or None for anchors given explicitly.
    - `homotopy`: "fixed-point" or "bounded".
    - `scaled`: whether the tracker worked in the problem's scaled units.

    **Returns:** a dict with every key of the schema's metadata block; the keys a command
    knows (`command`, `problem` label, `example`, `beta_deg`, `seed`) are None until the
    caller's `meta` fills them (see `metadata`).
    """
    return metadata(
        problem=type(problem).__name__,
        anchors=int(anchors),
        anchor_box=anchor_box,
        homotopy=homotopy,
        scaled=scaled,
        unknown_names=list(problem.unknown_names),
        coordinate_names=list(problem.coordinate_names),
        units=dict(problem.units),
    )


def metadata(**fields) -> dict[str, Any]:
    """The metadata block, with its keys in the schema's order: the package version and
    schema version first, then `fields` (keys the schema does not name come last).

    **Returns:** a new dict."""
    from . import __version__

    order = (
        "schema_version",
        "version",
        "command",
        "problem",
        "example",
        "beta_deg",
        "seed",
        "anchors",
        "anchor_box",
        "homotopy",
        "scaled",
        "unknown_names",
        "coordinate_names",
        "units",
    )
    base = {key: None for key in order}
    base["schema_version"] = SCHEMA_VERSION
    base["version"] = __version__
    base.update(fields)
    return base


def merge(meta: dict, extra: dict | None) -> dict:
    """`meta` with the entries of `extra` (a caller's `meta=`) set over it; None entries of
    `extra` do not erase what `meta` knows. **Returns:** a new dict."""
    out = dict(meta)
    for key, value in (extra or {}).items():
        if value is not None or key not in out:
            out[key] = value
    return out


def anchor_box_record(low, high, units: str) -> dict:
    """The `anchor_box` entry: `{"low": [...], "high": [...], "units": units}`.

    **Arguments:**

    - `low`, `high`: `(N,)` arrays, one bound per unknown.
    - `units`: "scaled" (the box is in the problem's scaled units) or "unknowns" (in the
        unknowns' own units).
    """
    return {
        "low": [float(x) for x in np.asarray(low)],
        "high": [float(x) for x in np.asarray(high)],
        "units": units,
    }


def solution_record(solution) -> dict[str, Any]:
    """A `Solution` as the schema's solution record: `t_f`, `cost`, `q_f` (named by the
    metadata's `coordinate_names`), `w` (named by `unknown_names`), `count`, `residual`,
    `kind`, `related`."""
    return {
        FINAL_TIME: _finite_or_none(solution.t_f),
        COST: float(solution.cost),
        CONFIGURATION: [float(x) for x in solution.q_f],
        UNKNOWNS: [float(x) for x in solution.w],
        "count": int(solution.count),
        "residual": float(solution.residual),
        "kind": solution.kind,
        "related": [{"index": int(i), "relation": r} for i, r in solution.related],
    }


def sweep_row(parameter: str, value: float, rank: int, solution) -> dict[str, Any]:
    """One row of a sweep: the parameter value, `rank` (0 = lowest cost), then the fields
    of the solution record without `w` and `related`."""
    record = solution_record(solution)
    row = {parameter: float(value), "rank": int(rank)}
    row.update({key: record[key] for key in ROW_FIELDS[1:]})
    row[CONFIGURATION] = record[CONFIGURATION]
    return row


def csv_header(parameter: str, meta: dict, rows: list[dict]) -> list[str]:
    """The CSV columns of a sweep table: names with their units, `q_f` spread over one
    column per coordinate, `q_f[x0] [m]`, ... (coordinates the metadata does not name are
    `q_f[0]`, ...)."""
    units = meta.get("units") or {}
    names = list(meta.get("coordinate_names") or [])
    size = len(rows[0][CONFIGURATION]) if rows else len(names)
    names = names if len(names) == size else [str(j) for j in range(size)]
    header = [column(parameter, units.get(parameter)), "rank"]
    header += [column(name, units.get(name)) for name in ROW_FIELDS[1:]]
    header += [column(f"{CONFIGURATION}[{c}]", units.get(c)) for c in names]
    return header


def csv_values(row: dict, parameter: str) -> list:
    """The CSV cells of one sweep row, in the order of `csv_header`."""
    values = [row[parameter]] + [row[name] for name in ROW_FIELDS]
    return values + list(row[CONFIGURATION])


def upgrade_row(row: dict) -> dict:
    """A sweep row as written by schema 1 (`tf`, `qf_0`, `qf_1`, ...) in this schema's
    names (`t_f`, `q_f`); a row in this schema is returned as it is."""
    if CONFIGURATION in row and "tf" not in row:
        return row
    out, qf = {}, {}
    for key, value in row.items():
        if key == "tf":
            out[FINAL_TIME] = value
        elif key.startswith("qf_") and key[3:].isdigit():
            qf[int(key[3:])] = value
        else:
            out[key] = value
    out[CONFIGURATION] = [qf[j] for j in sorted(qf)]
    return out
