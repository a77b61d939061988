// @ts-check
// The sweep page's logic without the DOM: which parameters can be swept, a varied range
// checked against the parameter's allowed range as sim_core.sweep checks it, the number of
// variants a design has, the variant table from its CSV, the Pareto front of two indicators
// (as sim_core.sweep.analysis.pareto_mask) and the time left from the progress seen.

/** @typedef {import("./vehicles.js").ParameterRow} ParameterRow */

/** @typedef {"grid" | "lhs" | "sobol"} Sample */

/** Grid levels of a new varied parameter (sim_core.sweep.DEFAULT_GRID_COUNT is 5). */
export const DEFAULT_COUNT = 3;
/** Variants a sweep may have through the API without `force` (backend API_MAX_VARIANTS). */
export const API_MAX_VARIANTS = 1000;
/** Variants a sweep may have at all (sim_core.sweep.MAX_VARIANTS). */
export const MAX_VARIANTS = 100_000;

/**
 * A parameter a sweep can vary: a dotted path holding a number (or an unset number with a
 * range, such as the road-load terms); tables, labels and lists cannot be swept.
 * @param {ParameterRow} row
 */
export function sweepable(row) {
  if (!row.path.includes(".")) return false;
  if (typeof row.value === "number") return true;
  return row.value === null && (row.minimum !== null || row.maximum !== null);
}

/**
 * Whether `value` is inside the row's allowed range (a round bracket excludes its bound).
 * @param {ParameterRow} row
 * @param {number} value
 */
export function inside(row, value) {
  const { minimum: lo, maximum: hi } = row;
  if (lo !== null && (row.minimum_exclusive ? value <= lo : value < lo)) return false;
  return !(hi !== null && (row.maximum_exclusive ? value >= hi : value > hi));
}

/**
 * The allowed range as sim_core writes it: "(500, 40000]".
 * @param {ParameterRow} row
 */
export function rangeText(row) {
  const left = row.minimum === null || row.minimum_exclusive ? "(" : "[";
  const right = row.maximum === null || row.maximum_exclusive ? ")" : "]";
  return `${left}${row.minimum ?? "−∞"}, ${row.maximum ?? "∞"}${right}`;
}

/**
 * A number in at most `digits` significant digits, without trailing zeros: 1599.9999 -> "1600".
 * @param {number | null | undefined} value
 * @param {number} [digits]
 */
export function short(value, digits = 4) {
  if (value === null || value === undefined || !Number.isFinite(value)) return "–";
  return String(Number(value.toPrecision(digits)));
}

/**
 * A starting range for a newly varied parameter: its value ± 20 % (whole numbers for a
 * whole-number parameter), each end kept inside the allowed range; empty ends when the vehicle
 * has no value.
 * @param {ParameterRow} row
 * @returns {[string, string]}
 */
export function defaultRange(row) {
  const value = typeof row.value === "number" ? row.value : null;
  let lo;
  let hi;
  if (value !== null && value !== 0) {
    [lo, hi] = [value - 0.2 * Math.abs(value), value + 0.2 * Math.abs(value)];
  } else if (row.minimum !== null && row.maximum !== null) {
    lo = row.minimum;
    hi = row.minimum + 0.1 * (row.maximum - row.minimum);
  } else return value === null ? ["", ""] : [String(value), ""];
  const round = (/** @type {number} */ x) => (row.integer ? Math.round(x) : Number(x.toPrecision(4)));
  [lo, hi] = [round(lo), round(hi)];
  const keep = (/** @type {number} */ x) => (inside(row, x) ? String(x) : value !== null && inside(row, value) ? String(value) : "");
  return [keep(lo), keep(hi)];
}

/**
 * What is wrong with one varied range before it is sent (sim_core.sweep.definition's checks
 * that need only the parameter's row): a missing or non-finite end, START not below STOP, an
 * end outside the allowed range, a fractional end of a whole-number parameter, a grid COUNT
 * below 2 or not whole. Empty: nothing.
 * @param {ParameterRow} row
 * @param {{ start: string, stop: string, count: string }} text the inputs' text
 * @param {Sample} sample
 * @returns {string[]}
 */
export function varyProblems(row, text, sample) {
  const problems = [];
  const start = text.start.trim() === "" ? NaN : Number(text.start);
  const stop = text.stop.trim() === "" ? NaN : Number(text.stop);
  if (!Number.isFinite(start)) problems.push("START must be a number");
  if (!Number.isFinite(stop)) problems.push("STOP must be a number");
  if (Number.isFinite(start) && Number.isFinite(stop)) {
    if (!(start < stop)) problems.push(`START must be below STOP, got ${start}:${stop}`);
    for (const [name, value] of /** @type {[string, number][]} */ ([["START", start], ["STOP", stop]])) {
      if (!inside(row, value)) problems.push(`${name} ${value} is outside the allowed range ${rangeText(row)} of ${row.path}`);
    }
    if (row.integer && !(Number.isInteger(start) && Number.isInteger(stop))) {
      problems.push(`${row.path} is a whole number: give whole START and STOP`);
    }
  }
  if (sample === "grid") {
    const count = Number(text.count);
    if (text.count.trim() === "" || !Number.isInteger(count)) problems.push("COUNT must be a whole number of levels");
    else if (count < 2) problems.push(`COUNT ${count} gives ${count <= 0 ? "zero variants" : "one level"}; give at least 2 levels`);
  }
  return problems;
}

/**
 * What is wrong with the design's `n` (lhs: variants, sobol: base points, a power of two).
 * @param {Sample} sample
 * @param {string} text
 * @returns {string | null}
 */
export function nProblem(sample, text) {
  if (sample === "grid") return null;
  const n = Number(text);
  if (text.trim() === "" || !Number.isInteger(n)) return `sample ${sample} needs n, a whole number of ${sample === "lhs" ? "variants" : "base points"}`;
  if (n <= 0) return `${n} gives zero variants; give at least 1`;
  if (n > MAX_VARIANTS) return `at most ${MAX_VARIANTS.toLocaleString("en")}`;
  if (sample === "sobol" && n & (n - 1)) return `Saltelli's Sobol' design needs a power of two base points (e.g. ${2 ** Math.floor(Math.log2(n))} or ${2 ** Math.ceil(Math.log2(n))}), got ${n}`;
  return null;
}

/**
 * How many variants a design has (a grid of an integer parameter may have fewer: repeated
 * whole levels are dropped by the server).
 * @param {Sample} sample
 * @param {number[]} counts grid levels per varied parameter
 * @param {number} n lhs variants / sobol base points
 */
export function variantCount(sample, counts, n) {
  if (sample === "grid") return counts.reduce((a, b) => a * b, 1);
  return sample === "lhs" ? n : n * (counts.length + 2);
}

/** What ends an unquoted CSV field: a comma, LF or CR. */
const FIELD_END = new Set([44, 10, 13]);

/**
 * Rows of CSV text (RFC 4180: quoted fields with "" for a quote, CRLF or LF line ends).
 * @param {string} text
 * @returns {string[][]}
 */
export function parseCsv(text) {
  /** @type {string[][]} */
  const rows = [];
  /** @type {string[]} */
  let row = [];
  let i = 0;
  const end = text.length;
  while (i < end) {
    let field = "";
    if (text[i] === '"') {
      i++;
      for (;;) {
        const quote = text.indexOf('"', i);
        if (quote < 0) {
          field += text.slice(i);
          i = end;
          break;
        }
        field += text.slice(i, quote);
        i = quote + 1;
        if (text[i] !== '"') break;
        field += '"';
        i++;
      }
    } else {
      let j = i;
      while (j < end && !FIELD_END.has(text.charCodeAt(j))) j++;
      field = text.slice(i, j);
      i = j;
    }
    row.push(field);
    if (text[i] === ",") {
      i++;
      if (i === end) row.push("");
      continue;
    }
    rows.push(row);
    row = [];
    i += text[i] === "\r" && text[i + 1] === "\n" ? 2 : 1;
  }
  if (row.length) rows.push(row); // the text ended with a comma
  return rows;
}

/**
 * One variant of a sweep's table: its number, status, error and every numeric column.
 * @typedef {{ variant: number, status: string, error: string, values: Record<string, number | null> }} VariantRow
 */

/**
 * The variant table of a sweep (GET /api/sweeps/{id}/table as CSV): its columns and its rows
 * with the numbers parsed (empty cells, text and booleans as null).
 * @param {string} text
 * @returns {{ columns: string[], rows: VariantRow[] }}
 */
export function variantTable(text) {
  const [columns = [], ...records] = parseCsv(text).filter((r) => r.length > 1 || r[0] !== "");
  const rows = records.map((record) => {
    /** @type {Record<string, number | null>} */
    const values = {};
    /** @type {Record<string, string>} */
    const raw = {};
    columns.forEach((name, j) => {
      const cell = record[j] ?? "";
      raw[name] = cell;
      const number = cell.trim() === "" ? NaN : Number(cell);
      values[name] = Number.isFinite(number) ? number : null;
    });
    return { variant: Number(raw.variant), status: raw.status || "", error: raw.error || "", values };
  });
  return { columns, rows };
}

/**
 * The numeric outputs of a table beside the varied parameters: the indicator scores
 * (`score.<indicator>`, `score.overall`) and per condition its metrics and predicted scores.
 * @param {string[]} columns
 * @param {string[]} paths the varied parameters
 * @param {VariantRow[]} rows
 */
export function outputColumns(columns, paths, rows) {
  const skip = new Set(["variant", "status", "error", ...paths]);
  return columns.filter((c) => !skip.has(c) && !c.endsWith(".status") && rows.some((r) => r.values[c] !== null));
}

/**
 * The points no other point matches or beats on both coordinates while beating it on one
 * (larger is better; as sim_core.sweep.analysis.pareto_mask). Points with a missing value are
 * never in it. Returns their ids in the order given.
 * @param {{ id: number, x: number | null, y: number | null }[]} points
 * @returns {number[]}
 */
export function paretoFront(points) {
  /** @type {{ id: number, x: number, y: number }[]} */
  const ok = [];
  for (const { id, x, y } of points) if (x !== null && y !== null && Number.isFinite(x) && Number.isFinite(y)) ok.push({ id, x, y });
  return ok.filter((p) => !ok.some((q) => q.x >= p.x && q.y >= p.y && (q.x > p.x || q.y > p.y))).map((p) => p.id);
}

/**
 * Seconds left from two observations of a sweep's progress (0–1) at times in ms, or null
 * while it cannot be told (no progress since the first observation).
 * @param {{ t: number, p: number }} first
 * @param {{ t: number, p: number }} now
 */
export function secondsLeft(first, now) {
  const gained = now.p - first.p;
  if (!(gained > 0) || now.p >= 1) return null;
  return ((now.t - first.t) / 1000) * ((1 - now.p) / gained);
}

/**
 * A duration in words: "45 s", "3 min 20 s", "2 h 05 min".
 * @param {number} seconds
 */
export function duration(seconds) {
  const s = Math.max(0, Math.round(seconds));
  if (s < 60) return `${s} s`;
  if (s < 3600) return `${Math.floor(s / 60)} min ${String(s % 60).padStart(2, "0")} s`;
  return `${Math.floor(s / 3600)} h ${String(Math.floor((s % 3600) / 60)).padStart(2, "0")} min`;
}
