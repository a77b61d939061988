// @ts-check
// Sessions: the list with status and completeness, the create form (variants, conditions by
// category or one by one, evaluators with their driving experience and gender, blinding, the
// cue profile every evaluator drives with), invites (re-issued per evaluator), open/close and
// delete; a session's trials (trials.js).

import { ApiError } from "../common/api.js";
import { clear, copyText, errorBox, h, table } from "../common/dom.js";
import { api, rememberedInvites, rememberInvites } from "./client.js";
import { trialsSection } from "./trials.js";

/** @typedef {import("./client.js").Invite} Invite */
/** @typedef {import("./vehicles.js").Vehicle} Vehicle */

/**
 * One vehicle of a session with its blind label (SessionVariantOut).
 * @typedef {{ id: number, label: string, name: string, preset: string, overrides: Record<string, unknown>, reference?: boolean }} SessionVariant
 */

/**
 * A panel member (EvaluatorOut).
 * @typedef {{ id: number, position: number, name: string, experience_years: number | null, gender: string | null }} Evaluator
 */

/**
 * An evaluation session (SessionOut).
 * @typedef {object} Session
 * @property {number} id
 * @property {string} name
 * @property {string} description
 * @property {"draft" | "open" | "closed"} status
 * @property {"rating" | "triangle" | "duo_trio" | "paired" | "staircase"} kind
 * @property {string | null} attribute
 * @property {boolean} blinded
 * @property {boolean} engineering_readouts
 * @property {boolean} allow_scoring_without_drive
 * @property {CueProfile | null} cues
 * @property {number} replicates
 * @property {number} seed
 * @property {SessionVariant[]} variants the compared vehicles
 * @property {SessionVariant | null} [reference] the reference vehicle, driven first in every condition
 * @property {boolean} [score_reference] the reference is scored too
 * @property {string[]} conditions
 * @property {Evaluator[]} evaluators
 * @property {number} scored_cells
 * @property {number} total_cells
 */

/**
 * A session's cue profile (backend/schemas/cues.py CueProfile).
 * @typedef {object} CueProfile
 * @property {{ enabled: boolean, surge_gain: number, tilt_gain: number, body_gain: number, shuffle_gain: number }} visual
 * @property {{ enabled: boolean, volume: number }} sound
 * @property {{ enabled: boolean, gain: number, threshold_mps3: number }} haptics
 */

/** @typedef {{ id: string, category: string, description: string, indicators: string[] }} Condition */

/**
 * The test matrix (GET /api/conditions), as far as the pages use it.
 * @typedef {object} Matrix
 * @property {{ id: string, title: string, indicators: string[] }[]} categories
 * @property {Condition[]} conditions
 */

/** @typedef {(session?: Session) => unknown} Refresh */

/**
 * What each kind of session asks, as the form and the session page say it.
 * @type {Record<string, string>}
 */
const KINDS = {
  rating: "Rating: every vehicle × condition driven and scored 1–7",
  triangle: "Triangle test (ISO 4120): three drives, two of the same vehicle; which is different?",
  duo_trio: "Duo–trio: a reference drive, then two; which is the reference's vehicle?",
  paired: "Paired comparison: two drives; which has more of an attribute?",
  staircase: "Staircase (just-noticeable difference): pairs of a standard and a comparison drive of one parameter",
};

/**
 * The pages of a session's results, by its kind.
 * @param {Session} session
 */
function resultLinks(session) {
  const id = session.id;
  if (session.kind === "rating") {
    return [h("a", { href: `#/sessions/${id}/results` }, "Results"), h("a", { href: `#/sessions/${id}/panel` }, "Panel performance")];
  }
  if (session.kind === "staircase") return [h("a", { href: `#/sessions/${id}/staircase` }, "Result")];
  return [h("a", { href: `#/sessions/${id}/discrimination` }, "Result")];
}

/**
 * The staircase's fields: the parameter, its standard and comparison values, the step rule.
 */
function staircaseFields() {
  /** @type {[string, string, Record<string, unknown>][]} */
  const specs = [
    ["parameter", "Parameter path", { value: "vcu.antijerk_time_constant_s", size: 36 }],
    ["standard", "Standard value", { type: "number", step: "any", value: 0.04 }],
    ["comparison", "Comparison at level 1 (the far end of the range)", { type: "number", step: "any", value: 0.24 }],
    ["start_level", "Start level (0–1)", { type: "number", step: "any", min: 0, max: 1, value: 1 }],
    ["step", "Step down after a right answer", { type: "number", step: "any", min: 0.005, max: 0.5, value: 0.05 }],
    ["target", "Target proportion right", { type: "number", step: "any", min: 0.55, max: 0.95, value: 0.75 }],
    ["max_reversals", "Stop after reversals", { type: "number", min: 2, max: 60, value: 12 }],
    ["max_trials", "or pairs", { type: "number", min: 5, max: 300, value: 80 }],
  ];
  const inputs = specs.map(([key, , attrs]) => h("input", { name: `staircase-${key}`, ...attrs }));
  const more = h("select", { name: "staircase-more" }, h("option", { value: "comparison" }, "the comparison"), h("option", { value: "standard" }, "the standard"));
  const element = h(
    "fieldset",
    { id: "staircase-fields", hidden: true },
    h("legend", {}, "Staircase (weighted up-down)"),
    specs.map(([, label], i) => h("label", {}, `${label} `, inputs[i])),
    h("label", {}, "Expected to have more of the attribute: ", more),
    h("p", { class: "muted small" }, "One vehicle and one condition; each pair is the standard and the comparison at the current level in a random order. After a right answer the level goes down by the step, after a wrong one up by step × target / (1 − target)."),
  );
  const value = () => {
    /** @type {Record<string, unknown>} */
    const out = { more: more.value };
    specs.forEach(([key], i) => {
      const text = inputs[i].value.trim();
      if (text === "") return;
      out[key] = key === "parameter" ? text : Number(text);
    });
    return out;
  };
  return { element, value };
}

/**
 * @param {number} done
 * @param {number} total
 */
function percent(done, total) {
  return total ? `${Math.round((100 * done) / total)} %` : "–";
}

/** @param {Session} session */
function completeness(session) {
  return h(
    "span",
    { class: "meter", title: `${session.scored_cells} of ${session.total_cells} trials fully scored` },
    h("progress", { max: session.total_cells || 1, value: session.scored_cells }),
    ` ${session.scored_cells}/${session.total_cells} (${percent(session.scored_cells, session.total_cells)})`,
  );
}

/**
 * @param {number} id
 * @param {"open" | "close"} action
 * @returns {Promise<Session>}
 */
async function setStatus(id, action) {
  return api(`/api/sessions/${id}/${action}`, { method: "POST" });
}

/**
 * @param {Session} session
 * @returns {Promise<boolean>} whether it was deleted
 */
async function confirmDelete(session) {
  const ok = window.confirm(`Delete session "${session.name}" with all its evaluators, scores and recorded drives? This cannot be undone.`);
  if (!ok) return false;
  await api(`/api/sessions/${session.id}`, { method: "DELETE" });
  return true;
}

/**
 * A click handler that runs `action` and, when it fails, says why beside the button.
 * @param {() => Promise<unknown>} action
 */
function guarded(action) {
  return async (/** @type {MouseEvent} */ event) => {
    const cell = /** @type {HTMLElement} */ (/** @type {HTMLElement} */ (event.currentTarget).parentElement);
    cell.querySelector(":scope > .error")?.remove();
    try {
      await action();
    } catch (error) {
      cell.append(errorBox(error));
    }
  };
}

/**
 * @param {Session} session
 * @param {Refresh} refresh
 */
function statusButtons(session, refresh) {
  const buttons = [];
  if (session.status !== "open") {
    buttons.push(h("button", { type: "button", class: "open", onclick: guarded(async () => refresh(await setStatus(session.id, "open"))) }, session.status === "closed" ? "Re-open" : "Open"));
  }
  if (session.status === "open") {
    buttons.push(h("button", { type: "button", class: "close", onclick: guarded(async () => refresh(await setStatus(session.id, "close"))) }, "Close"));
  }
  return buttons;
}

/**
 * @param {Session} session
 * @param {Refresh} reload
 */
function sessionRow(session, reload) {
  return h(
    "tr",
    { dataset: { session: session.id } },
    h("td", {}, h("a", { href: `#/sessions/${session.id}` }, session.name)),
    h("td", {}, h("span", { class: `status ${session.status}` }, session.status)),
    h("td", {}, [...session.variants, ...(session.reference ? [session.reference] : [])].map((v) => `${v.label}: ${v.name}`).join(", ")),
    h("td", { class: "num" }, session.evaluators.length),
    h("td", {}, completeness(session)),
    h(
      "td",
      { class: "actions" },
      statusButtons(session, reload),
      h("a", { href: `#/sessions/${session.id}/progress` }, "Progress"),
      resultLinks(session),
      h("button", { type: "button", class: "danger", onclick: guarded(async () => (await confirmDelete(session)) && reload()) }, "Delete"),
    ),
  );
}

/**
 * A link with its copy button (and whether the copy worked).
 * @param {string} url
 */
function linkWithCopy(url) {
  const status = h("span", { class: "muted copy-status" });
  return [
    h("input", { class: "invite", readonly: true, value: url, size: 60 }),
    " ",
    h("button", { type: "button", class: "copy", onclick: async () => (status.textContent = (await copyText(url)) ? " copied" : " copy failed") }, "Copy"),
    status,
  ];
}

/** @param {Invite[]} invites */
function invitesBlock(invites) {
  if (!invites.length) return null;
  return h(
    "section",
    { class: "card", id: "invites" },
    h("h2", {}, "Invite links"),
    h("p", {}, "Each evaluator opens their own link (it carries their token). Copy them now: a token is shown only when it is issued."),
    table(
      ["Evaluator", "Link", ""],
      invites.map((invite) => {
        const [input, , button, status] = linkWithCopy(invite.url);
        return h("tr", { dataset: { evaluator: invite.evaluator_id } }, h("td", {}, invite.name), h("td", {}, input), h("td", {}, button, status));
      }),
    ),
  );
}

/**
 * Check boxes of the conditions, grouped by category (a box for the whole category), all
 * checked; `selected()` the checked ids, `set(ids)` checks exactly `ids`.
 * @param {Matrix} matrix
 */
export function conditionPicker(matrix) {
  /** @type {Map<string, HTMLInputElement>} */
  const boxes = new Map();
  const groups = matrix.categories.map((category) => {
    const conditions = matrix.conditions.filter((c) => c.category === category.id);
    const all = h("input", { type: "checkbox", checked: true, class: "category", value: category.id });
    /** @type {HTMLInputElement[]} the category's boxes */
    const own = [];
    const items = conditions.map((c) => {
      const box = h("input", { type: "checkbox", checked: true, name: "condition", value: c.id });
      boxes.set(c.id, box);
      own.push(box);
      box.addEventListener("change", () => {
        const states = own.map((x) => x.checked);
        all.checked = states.every(Boolean);
        all.indeterminate = !all.checked && states.some(Boolean);
      });
      return h("label", { class: "condition", title: c.description }, box, ` ${c.id}`);
    });
    all.addEventListener("change", () => {
      for (const box of own) box.checked = all.checked;
      all.indeterminate = false;
    });
    return h(
      "fieldset",
      { class: "category-group" },
      h("legend", {}, h("label", {}, all, ` ${category.title} (${conditions.length}) — ${category.indicators.join(", ")}`)),
      h("div", { class: "conditions" }, items),
    );
  });
  const set = (/** @type {Iterable<string>} */ ids) => {
    const wanted = new Set(ids);
    for (const [id, box] of boxes) box.checked = wanted.has(id);
    for (const box of boxes.values()) box.dispatchEvent(new Event("change"));
  };
  return { element: h("div", {}, groups), selected: () => [...boxes.entries()].filter(([, b]) => b.checked).map(([id]) => id), set };
}

/** Genders offered in the form (any other text may be typed). */
const GENDERS = ["female", "male", "diverse"];

/**
 * One evaluator slot of the create form: name, driving experience and gender (optional).
 * @param {number} index
 */
function evaluatorSlot(index) {
  const name = h("input", { name: "evaluator-name", required: true, size: 24, value: `Evaluator ${index + 1}` });
  const experience = h("input", { name: "evaluator-experience", type: "number", min: 0, max: 80, step: "any", size: 6, placeholder: "years" });
  const gender = h("input", { name: "evaluator-gender", list: "genders", size: 10, maxlength: 32, placeholder: "optional" });
  const error = h("div", { class: "field-error" });
  const row = h("tr", { class: "slot", dataset: { slot: index } }, h("td", { class: "num" }, index + 1), h("td", {}, name), h("td", {}, experience), h("td", {}, gender), h("td", {}, error));
  return {
    row,
    name,
    error,
    /** The slot as the API takes it (EvaluatorIn). */
    value: () => {
      /** @type {{ name: string, experience_years?: number, gender?: string }} */
      const member = { name: name.value.trim() };
      if (experience.value.trim() !== "") member.experience_years = Number(experience.value);
      if (gender.value.trim() !== "") member.gender = gender.value.trim();
      return member;
    },
  };
}

/**
 * The evaluator slots: how many, and per slot name, driving experience and gender; names can
 * also be pasted one per line.
 */
function evaluatorSlots() {
  const count = h("input", { type: "number", name: "evaluators", min: 1, max: 64, value: 8 });
  const body = h("tbody");
  /** @type {ReturnType<typeof evaluatorSlot>[]} */
  const slots = [];
  const resize = (/** @type {number} */ n) => {
    const wanted = Math.max(1, Math.min(64, n || 1));
    while (slots.length < wanted) {
      const slot = evaluatorSlot(slots.length);
      slots.push(slot);
      body.append(slot.row);
    }
    while (slots.length > wanted) slots.pop()?.row.remove();
    count.value = String(wanted);
  };
  resize(8);
  count.addEventListener("change", () => resize(Number(count.value)));
  const names = h("textarea", { name: "names", rows: 3, cols: 30, placeholder: "one name per line" });
  names.addEventListener("input", () => {
    const lines = names.value.split("\n").map((x) => x.trim()).filter(Boolean);
    if (!lines.length) return;
    resize(lines.length);
    lines.forEach((line, i) => (slots[i].name.value = line));
  });
  const element = h(
    "fieldset",
    { id: "evaluator-slots" },
    h("legend", {}, "Evaluators"),
    h("label", {}, "Number ", count),
    h("label", {}, "Paste names (one per line) ", names),
    h("datalist", { id: "genders" }, GENDERS.map((g) => h("option", { value: g }))),
    h("table", { class: "slots" }, h("thead", {}, h("tr", {}, ["#", "Name", "Driving experience [years]", "Gender", ""].map((x) => h("th", {}, x)))), body),
    h("p", { class: "muted small" }, "Experience and gender are optional; the results describe the panel by them (e.g. “8 evaluators, 6 male 2 female, driving experience 3–20 years”)."),
  );
  return {
    element,
    values: () => slots.map((slot) => slot.value()),
    /**
     * Show the API's errors of `evaluators[i].…` in their slot; returns the others.
     * @param {import("../common/api.js").FieldError[]} errors
     */
    showErrors: (errors) => {
      for (const slot of slots) slot.error.textContent = "";
      return errors.filter((e) => {
        const match = e.field.match(/^evaluators\[(\d+)\]\.?(.*)$/);
        const slot = match ? slots[Number(match[1])] : undefined;
        if (!match || !slot) return true;
        slot.error.textContent = `${match[2] || "evaluator"}: ${e.message}`;
        return false;
      });
    },
  };
}

/**
 * The cue profile part of the form: each cue on or off with its settings (the defaults of
 * backend/schemas/cues.py), or no cues at all. `value()` is the request's `cues`.
 */
function cueFields() {
  /** @param {string} name @param {number} value @param {number} max @param {number} step */
  const number = (name, value, max, step) =>
    h("input", { type: "number", name, value: String(value), min: "0", max: String(max), step: String(step), class: "gain" });
  const on = (/** @type {string} */ name) => h("input", { type: "checkbox", name, checked: true });
  const any = on("cues");
  const visual = on("cue-visual");
  const sound = on("cue-sound");
  const haptics = on("cue-haptics");
  const gains = {
    surge_gain: number("surge_gain", 1, 3, 0.1),
    tilt_gain: number("tilt_gain", 1, 3, 0.1),
    body_gain: number("body_gain", 1, 5, 0.1),
    shuffle_gain: number("shuffle_gain", 1, 5, 0.1),
  };
  const volume = number("volume", 0.7, 1, 0.05);
  const rumbleGain = number("rumble_gain", 1, 3, 0.1);
  const threshold = number("threshold_mps3", 1, 50, 0.5);
  const element = h(
    "fieldset",
    { id: "cue-profile" },
    h("legend", {}, "Cues (the same for every evaluator of the session)"),
    h("label", {}, any, " Cue profile (off: the 3D chase view only, no sound, no rumble)"),
    h(
      "div",
      { class: "cue-row" },
      h("label", {}, visual, " Visual motion cueing in the driver's-eye view"),
      ...Object.entries(gains).map(([key, input]) => h("label", {}, ` ${key.replace("_gain", "")} `, input)),
    ),
    h("div", { class: "cue-row" }, h("label", {}, sound, " Sound"), h("label", {}, " volume ", volume)),
    h(
      "div",
      { class: "cue-row" },
      h("label", {}, haptics, " Gamepad rumble"),
      h("label", {}, " gain ", rumbleGain),
      h("label", {}, " threshold (m/s³) ", threshold),
    ),
  );
  return {
    element,
    value: () => {
      if (!any.checked) return null;
      /** @param {HTMLInputElement} input */
      const num = (input) => (input.value.trim() === "" ? input.value : Number(input.value));
      return {
        visual: {
          enabled: visual.checked,
          ...Object.fromEntries(Object.entries(gains).map(([key, input]) => [key, num(input)])),
        },
        sound: { enabled: sound.checked, volume: num(volume) },
        haptics: { enabled: haptics.checked, gain: num(rumbleGain), threshold_mps3: num(threshold) },
      };
    },
  };
}

/**
 * A session's cue profile in words.
 * @param {CueProfile | null} cues
 */
export function cuesText(cues) {
  if (!cues) return "none (3D chase view only)";
  const parts = [];
  const v = cues.visual;
  if (v.enabled) parts.push(`visual (surge ${v.surge_gain}, tilt ${v.tilt_gain}, body ${v.body_gain}, shuffle ${v.shuffle_gain})`);
  if (cues.sound.enabled) parts.push(`sound (volume ${cues.sound.volume})`);
  if (cues.haptics.enabled) parts.push(`rumble (gain ${cues.haptics.gain}, threshold ${cues.haptics.threshold_mps3} m/s³)`);
  return parts.length ? parts.join(", ") : "all off";
}

/**
 * @param {Vehicle[]} vehicles
 * @param {Matrix} matrix
 * @param {(created: Session & { invites: Invite[] }) => void} onCreated
 * @param {string[]} [preselected] the vehicles checked at first (ids as text), e.g. the
 *   variants just saved from a sweep; default: the first vehicle
 */
function createForm(vehicles, matrix, onCreated, preselected = []) {
  const errors = h("div");
  const name = h("input", { name: "name", required: true, size: 40, value: "Panel evaluation" });
  const description = h("textarea", { name: "description", rows: 2, cols: 60 });
  const chosen = new Set(preselected.filter((id) => vehicles.some((v) => String(v.id) === id)));
  const variantInputs = vehicles.map((v, i) => h("input", { type: "checkbox", name: "variant", value: String(v.id), checked: chosen.size ? chosen.has(String(v.id)) : i === 0 }));
  const variantBoxes = vehicles.map((v, i) => h("label", { class: "variant" }, variantInputs[i], ` ${v.name} (${v.kind})`));
  const picker = conditionPicker(matrix);
  const panel = evaluatorSlots();
  const blinded = h("input", { type: "checkbox", name: "blinded", checked: true });
  const engineering = h("input", { type: "checkbox", name: "engineering_readouts" });
  const undriven = h("input", { type: "checkbox", name: "allow_scoring_without_drive" });
  const cues = cueFields();
  // a reference vehicle: driven first in every condition, "Reference", never blinded
  const reference = h(
    "select",
    { name: "reference" },
    h("option", { value: "" }, "none"),
    vehicles.map((v) => h("option", { value: String(v.id) }, `${v.name} (${v.kind})`)),
  );
  const scoreReference = h("input", { type: "checkbox", name: "score_reference" });
  const referenceChoice = h(
    "fieldset",
    { id: "reference-choice" },
    h("legend", {}, "Reference vehicle"),
    h("label", {}, "Reference ", reference),
    " ",
    h("label", {}, scoreReference, " score it too"),
    h("p", { class: "muted small" }, "In every condition each evaluator drives the reference first (labelled “Reference”, never blinded), then the session's vehicles — with replicates, again in every round; rating sessions only; their score form says 4 = as good as the reference just driven and lets them drive it again. Not scored unless chosen: its trials then count toward no completeness."),
  );
  const replicates = h("input", { type: "number", name: "replicates", min: 1, max: 3, value: 1, size: 3 });
  const kind = h("select", { name: "kind", id: "session-kind" }, Object.entries(KINDS).map(([value, text]) => h("option", { value }, text)));
  const indicators = [...new Set(matrix.categories.flatMap((c) => c.indicators))];
  const attribute = h("select", { name: "attribute", id: "session-attribute" }, indicators.map((i) => h("option", { value: i }, i.replaceAll("_", " "))));
  const attributeRow = h("label", { hidden: true }, "Attribute asked about ", attribute, h("span", { class: "muted" }, " (“which has more …?”; in a paired comparison the second vehicle chosen is the one expected to have more)"));
  const staircase = staircaseFields();
  const kindNote = h("p", { class: "muted small", hidden: true }, "A difference test compares exactly two vehicles, blind: its drives are shown as “Drive 1/2/3” only, the serving orders counterbalanced over the evaluators; each evaluator answers one set per condition and replicate.");
  kind.addEventListener("change", () => {
    attributeRow.hidden = kind.value !== "paired" && kind.value !== "staircase";
    kindNote.hidden = kind.value === "rating" || kind.value === "staircase";
    staircase.element.hidden = kind.value !== "staircase";
    // only a rating session drives a reference vehicle first (the API refuses one otherwise)
    referenceChoice.hidden = kind.value !== "rating";
  });
  const form = h(
    "form",
    { class: "card", id: "create-session", novalidate: true },
    h("h2", {}, "New evaluation session"),
    h("label", {}, "Name ", name),
    h("label", {}, "Description ", description),
    h("label", {}, "Kind ", kind),
    kindNote,
    attributeRow,
    staircase.element,
    h("fieldset", {}, h("legend", {}, "Vehicle variants"), variantBoxes),
    referenceChoice,
    h("fieldset", {}, h("legend", {}, "Test conditions"), picker.element),
    panel.element,
    h("label", {}, "Replicates ", replicates, h("span", { class: "muted" }, " (each evaluator drives and scores every trial 1–3 times; the repeats are spread through the order, never back to back)")),
    h("label", {}, blinded, " Blinded (evaluators see “Vehicle A/B” only)"),
    h("label", {}, engineering, " Engineering readouts for evaluators (acceleration, jerk, powers and their charts while driving; off: only what a driver sees)"),
    h("label", {}, undriven, " Allow scoring a trial before it was driven (off: a trial is scored after its drive)"),
    cues.element,
    errors,
    h("button", { type: "submit" }, "Create session"),
  );
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    clear(errors);
    /** @type {Record<string, unknown>} */
    const body = {
      name: name.value,
      description: description.value,
      kind: kind.value,
      variants: variantInputs.filter((b) => b.checked).map((b) => (/^\d+$/.test(b.value) ? Number(b.value) : b.value)),
      conditions: picker.selected(),
      evaluators: panel.values(),
      blinded: blinded.checked,
      engineering_readouts: engineering.checked,
      allow_scoring_without_drive: undriven.checked,
      cues: cues.value(),
      reference: reference.value && kind.value === "rating" ? (/^\d+$/.test(reference.value) ? Number(reference.value) : reference.value) : null,
      score_reference: Boolean(reference.value) && kind.value === "rating" && scoreReference.checked,
      replicates: Number(replicates.value),
    };
    if (kind.value === "paired" || kind.value === "staircase") body.attribute = attribute.value;
    if (kind.value === "staircase") body.staircase = staircase.value();
    try {
      const created = await api("/api/sessions", { method: "POST", body });
      rememberInvites(created.id, created.invites);
      onCreated(created);
    } catch (error) {
      const fields = error instanceof ApiError ? error.errors : [];
      if (!fields.length) {
        errors.append(errorBox(error));
        return;
      }
      // each field error once: beside its evaluator slot, or listed under one summary line
      const rest = panel.showErrors(fields);
      const where = rest.length < fields.length ? " (see the evaluators above)" : "";
      errors.append(
        h("div", { class: "error", role: "alert" }, `The session was not created: ${fields.length === 1 ? "one field needs" : `${fields.length} fields need`} a change${where}.`),
        ...rest.map((e) => h("div", { class: "field-error" }, `${e.field}: ${e.message}`)),
      );
    }
  });
  return form;
}

/**
 * The sessions list and the create form; `query` `variants=3,4` (vehicle ids) checks those
 * vehicles in the form and scrolls to it (the sweep page's link to its saved variants).
 * @param {HTMLElement} main
 * @param {string} [query]
 */
export async function sessionsPage(main, query = "") {
  /** @type {[Session[], Vehicle[], Matrix]} */
  const [sessions, vehicles, matrix] = await Promise.all([api("/api/sessions"), api("/api/vehicles"), api("/api/conditions")]);
  const list = h("section", { class: "card" }, h("h1", {}, "Evaluation sessions"));
  const reload = () => sessionsPage(main);
  list.append(
    sessions.length
      ? table(["Name", "Status", "Vehicles", "Evaluators", "Completeness", ""], sessions.map((s) => sessionRow(s, reload)), { id: "sessions" })
      : h("p", {}, "No sessions yet."),
  );
  const preselected = (new URLSearchParams(query).get("variants") || "").split(",").filter((id) => /^\d+$/.test(id));
  const form = createForm(
    vehicles,
    matrix,
    (created) => {
      location.hash = `#/sessions/${created.id}`;
    },
    preselected,
  );
  main.replaceChildren(list, form);
  if (preselected.length) form.scrollIntoView();
}

/**
 * One session: its set-up, invite links, status buttons, links to its pages and its trials.
 * @param {HTMLElement} main
 * @param {number} id
 */
export async function sessionPage(main, id) {
  /** @type {Session} */
  const session = await api(`/api/sessions/${id}`);
  const invites = rememberedInvites(id);
  const inviteHolder = h("div");
  /**
   * Issue a new link for `evaluator` once the admin confirmed that the old one stops
   * working; show it in the evaluator's row with a copy button.
   * @param {Evaluator} evaluator
   * @param {HTMLElement} cell where the new link is shown
   */
  const reissue = async (evaluator, cell) => {
    const ok = window.confirm(`Issue a new invite link for ${evaluator.name}? Their current link stops working at once; only the new link opens their trials (scores already given are kept).`);
    if (!ok) return;
    /** @type {Invite} */
    const invite = await api(`/api/sessions/${id}/evaluators/${evaluator.id}/invite`, { method: "POST" });
    const known = rememberedInvites(id).filter((x) => x.evaluator_id !== invite.evaluator_id);
    known.push(invite);
    known.sort((a, b) => a.evaluator_id - b.evaluator_id);
    rememberInvites(id, known);
    cell.replaceChildren(h("div", { class: "new-invite" }, h("span", { class: "ok" }, "New link (the old one no longer works): "), ...linkWithCopy(invite.url)));
    inviteHolder.replaceChildren(invitesBlock(known) || "");
  };
  inviteHolder.append(invitesBlock(invites) || "");
  const trialsHolder = h("div", { id: "trials-holder" });
  trialsSection(session)
    .then((section) => trialsHolder.replaceChildren(section))
    .catch((error) => trialsHolder.replaceChildren(errorBox(error)));
  const refresh = () => sessionPage(main, id);
  main.replaceChildren(
    h(
      "section",
      { class: "card" },
      h("h1", {}, session.name, " ", h("span", { class: `status ${session.status}` }, session.status)),
      session.description ? h("p", {}, session.description) : null,
      h("p", { id: "session-kind" }, KINDS[session.kind] || session.kind, session.attribute ? ` — attribute: ${session.attribute.replaceAll("_", " ")}` : ""),
      h("p", {}, `Blinded: ${session.blinded ? "yes" : "no"} · engineering readouts: ${session.engineering_readouts ? "shown" : "hidden"} · scoring ${session.allow_scoring_without_drive ? "allowed before the drive" : "after the drive"} · seed ${session.seed} · ${session.conditions.length} conditions · ${session.replicates} replicate${session.replicates === 1 ? "" : "s"} · `, completeness(session)),
      h("p", { id: "session-cues" }, `Cues: ${cuesText(session.cues)}`),
      h(
        "p",
        { class: "actions" },
        statusButtons(session, refresh),
        h("a", { href: `#/sessions/${id}/progress` }, "Progress"),
        resultLinks(session),
        h("a", { href: `#/sessions/${id}/replay` }, "Trial replay"),
        h("button", { type: "button", class: "danger", onclick: async () => (await confirmDelete(session)) && (location.hash = "#/sessions") }, "Delete"),
      ),
      table(
        ["Vehicle", "Name", "Preset", "Overrides"],
        [...session.variants, ...(session.reference ? [session.reference] : [])].map((v) =>
          h(
            "tr",
            v.reference ? { class: "reference", dataset: { reference: "true" } } : {},
            h("td", {}, v.label, v.reference ? h("span", { class: "muted small" }, session.score_reference ? " (driven first in every condition, scored)" : " (driven first in every condition, not scored)") : ""),
            h("td", {}, v.name),
            h("td", {}, v.preset),
            h("td", {}, h("code", {}, JSON.stringify(v.overrides))),
          ),
        ),
        { id: "session-vehicles" },
      ),
      h("h2", {}, "Evaluators"),
      h("p", { class: "muted" }, "An invite link is shown only when it is issued. To give an evaluator their link again, re-issue it: the new link replaces the old one."),
      table(
        ["#", "Name", "Driving experience [years]", "Gender", "Invite link"],
        session.evaluators.map((e) => {
          const cell = h("td", { class: "invite-cell" });
          cell.append(h("button", { type: "button", class: "reissue", onclick: () => reissue(e, cell).catch((err) => cell.append(errorBox(err))), title: "Issue a new link; the old one stops working" }, "Re-issue link"));
          return h("tr", { dataset: { evaluator: e.id } }, h("td", {}, e.position + 1), h("td", { class: "name" }, e.name), h("td", { class: "num experience" }, e.experience_years ?? "–"), h("td", { class: "gender" }, e.gender ?? "–"), cell);
        }),
        { id: "evaluators" },
      ),
    ),
    inviteHolder,
    trialsHolder,
  );
}
