"""A sweep's payload as text, as a table (one row per variant) and as a .parquet or .csv file.

The table (:func:`variant_table`) has per variant: ``variant``, one column per varied path,
``status`` and ``error``, ``score.<indicator>`` and ``score.overall``, then per condition
``<condition>.status``, ``<condition>.<metric>`` for every metric and
``<condition>.score.<indicator>`` (anchored to the reference when there is one, the packaged
scores then in ``<condition>.score_absolute.<indicator>``). A .parquet file carries the sweep's
definition, analysis and execution record as JSON in its schema metadata (key ``sweep``).
Files are written whole or not at all (a temporary file renamed into place).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from sim_core.sweep.chunk import clean

TOP_VARIANTS = 20
TOP_METRICS = 5


def variant_table(payload: dict[str, Any]) -> pd.DataFrame:
    """One row per variant (see the module docstring)."""
    paths = [v["path"] for v in payload["definition"]["vary"]]
    names = payload["analysis"]["indicators"]
    rows = []
    for v in payload["variants"]:
        row: dict[str, Any] = {"variant": v["variant"], **{p: v["params"][p] for p in paths}}
        row["status"] = v["status"]
        row["error"] = v["error"]
        for k in [*names, "overall"]:
            row[f"score.{k}"] = v["scores"].get(k)
        for r in v["results"]:
            c = r["condition"]
            row[f"{c}.status"] = r["status"]
            for k, val in r["metrics"].items():
                row[f"{c}.{k}"] = val
            for k, val in r["predicted_scores"].items():
                row[f"{c}.score.{k}"] = val
            for k, val in r.get("predicted_scores_absolute", {}).items():
                row[f"{c}.score_absolute.{k}"] = val
        rows.append(row)
    return pd.DataFrame(rows)


def write_table(payload: dict[str, Any], path: Path) -> None:
    """The variant table to ``path`` (.parquet with the record in its metadata, or .csv)."""
    table = variant_table(payload)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        if path.suffix.lower() == ".parquet":
            import pyarrow as pa
            import pyarrow.parquet as pq

            arrow = pa.Table.from_pandas(table, preserve_index=False)
            record = clean({k: payload[k] for k in ("definition", "analysis", "execution")})
            meta = dict(arrow.schema.metadata or {})
            meta[b"sweep"] = json.dumps(record).encode()
            pq.write_table(arrow.replace_schema_metadata(meta), tmp)
        else:
            table.to_csv(tmp, index=False)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _fmt_params(params: dict[str, Any], paths: Sequence[str]) -> list[Any]:
    return [params.get(p) for p in paths]


def _short(path: str) -> str:
    return path.rsplit(".", 1)[-1] if path.count(".") > 1 else path


def text_report(payload: dict[str, Any]) -> str:
    """The sweep's result for a terminal."""
    from sim_core.cli import _fmt, _table

    d = payload["definition"]
    a = payload["analysis"]
    ex = payload["execution"]
    paths = [v["path"] for v in d["vary"]]
    names = a["indicators"]
    variants = payload["variants"]
    vehicle = d["vehicle"]
    head = f"sweep of {vehicle['name']} ({vehicle['source']})"
    if vehicle["overrides"]:
        head += f", overrides {vehicle['overrides']}"
    design = f"{d['sample']}" + (f", n = {d['n']}, seed {d['seed']}" if d["n"] else "")
    out = [
        head,
        f"{len(variants)} variants ({design}) of {', '.join(paths)} x "
        f"{len(d['conditions'])} conditions",
    ]
    if payload["reference"] is not None:
        ref = payload["reference"]["vehicle"]["name"]
        out.append(f"predicted scores 1-7 anchored to {ref}: 4 = {ref}")
    else:
        out.append("predicted scores 1-7 (mean over the conditions rating each indicator)")
    where = ex["executor"] + (f" {ex['scheduler']}" if ex["scheduler"] else "")
    out.append(
        f"executor: {where}, {ex['workers']} workers, {ex['chunks']} chunks of up to "
        f"{ex['chunk_variants']} variants"
    )

    def ranked(vs: list[dict[str, Any]]) -> list[dict[str, Any]]:
        return sorted(vs, key=lambda v: (-(v["scores"].get("overall") or -1.0), v["variant"]))

    shown = ranked(variants)[:TOP_VARIANTS]
    headers = ["variant", *map(_short, paths), *names, "overall", "not ok"]
    rows = [
        [str(v["variant"]), *_fmt_params(v["params"], paths)]
        + [v["scores"].get(k) for k in [*names, "overall"]]
        + [v["status"] if v["status"] != "ok"
           else str(sum(r["status"] != "ok" for r in v["results"]))]
        for v in shown
    ]  # fmt: skip
    title = "variants" if len(shown) == len(variants) else (
        f"variants: the {len(shown)} best overall of {len(variants)}"
    )  # fmt: skip
    out += ["", title, _table(headers, rows)]
    invalid = [v for v in variants if v["status"] != "ok"]
    for v in invalid[:5]:
        out.append(f"variant {v['variant']} invalid: {v['error']}")
    if len(invalid) > 5:
        out.append(f"… and {len(invalid) - 5} more invalid variants")

    by_id = {v["variant"]: v for v in variants}
    best_rows = []
    for b in a["best"]:
        params = by_id[b["variant"]]["params"] if b["variant"] is not None else {}
        best_rows.append(
            [b["indicator"], "–" if b["variant"] is None else str(b["variant"]), b["score"],
             str(b["ties"]), *_fmt_params(params, paths)]
        )  # fmt: skip
    best_headers = ["indicator", "variant", "score", "ties", *map(_short, paths)]
    out += ["", "best per indicator (ties: variants sharing that score)",
            _table(best_headers, best_rows)]  # fmt: skip

    p = a["pareto"]
    why = {
        "asked": "as asked",
        "all": "no indicators conflict: all of them",
        "conflicts": "conflicting: "
        + ", ".join(f"{c['a']} vs {c['b']} rho = {c['spearman']:.2f}" for c in p["conflicts"]),
    }[p["chosen_by"]]
    pareto_rows = [
        [str(i), *_fmt_params(by_id[i]["params"], paths),
         *[by_id[i]["scores"].get(k) for k in p["indicators"]]]
        for i in p["variants"][:TOP_VARIANTS]
    ]  # fmt: skip
    out += [
        "",
        f"Pareto set over {', '.join(p['indicators'])} ({why}): {len(p['variants'])} variants",
        _table(["variant", *map(_short, paths), *p["indicators"]], pareto_rows),
    ]

    s = a["sensitivity"]
    index = s["index"]
    lookup = {(r["output"], r["parameter"]): r for r in s["rows"]}
    score_outputs = [f"score.{k}" for k in [*names, "overall"]]
    headers = ["output"] + [f"{_short(pp)} {h}" for pp in paths for h in ("rho", *index)]
    rows = []
    for o in score_outputs:
        row: list[Any] = [o]
        for pp in paths:
            r = lookup.get((o, pp), {})
            row += [r.get("spearman"), *[r.get(h) for h in index]]
        rows.append(row)
    out += [
        "",
        f"sensitivity of the scores (rho: Spearman's rank correlation; {', '.join(index)}: "
        f"{s['method']})",
        _table(headers, rows),
    ]
    metric_rows = [r for r in s["rows"] if not r["output"].startswith("score.")]
    for pp in paths:
        top = sorted(
            (r for r in metric_rows if r["parameter"] == pp and r["spearman"] is not None),
            key=lambda r: -abs(r["spearman"]),
        )[:TOP_METRICS]
        if top:
            listed = ", ".join(f"{r['output']} ({r['spearman']:+.2f})" for r in top)
            out.append(f"metrics most sensitive to {pp}: {listed}")

    out.append("")
    for e in ex["events"]:
        if e["event"] == "result_lost":
            out.append(
                f"at {e['t_s']:.1f} s: chunk {e['chunk']} had finished on a worker that died "
                "before its result was read; it ran again"
            )
        elif e["event"] != "worker":
            extra = f", chunks {e['chunks']} were on it" if e.get("chunks") else ""
            out.append(f"at {e['t_s']:.1f} s: {e['event'].replace('_', ' ')} {e['worker']}{extra}")
    for r in ex["rescheduled_chunks"]:
        out.append(f"chunk {r['chunk']} ran again after {r['lost_workers']} lost worker(s)")
    kernel = ex["kernel"]
    if kernel["loaded_in_tasks"] or kernel["compiled_in_tasks"]:
        out.append(
            f"kernel: {kernel['loaded_in_tasks']} functions loaded and "
            f"{kernel['compiled_in_tasks']} compiled inside tasks"
        )
    out.append(
        f"{len(variants)} variants x {len(d['conditions'])} conditions in {ex['wall_s']:.1f} s: "
        f"{_fmt(ex['sim_s'])} simulated s, {_fmt(ex['sim_s_per_wall_s'])} simulated s per wall s"
    )
    return "\n".join(out)
