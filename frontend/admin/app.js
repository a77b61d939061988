// @ts-check
// The admin dashboard: log-in with the admin token, then a hash router over the pages.

import { ApiError } from "../common/api.js";
import { byId, errorBox, h } from "../common/dom.js";
import { api, clearToken, setToken, token } from "./client.js";
import { discriminationPage } from "./discrimination.js";
import { panelPage } from "./panel.js";
import { progressPage } from "./progress.js";
import { replayPage } from "./replay.js";
import { resultsPage } from "./results.js";
import { sessionPage, sessionsPage } from "./sessions.js";
import { staircasePage } from "./staircase.js";
import { sweepPage, sweepsPage } from "./sweeps.js";
import { vehiclesPage } from "./vehicles.js";

/**
 * A page: renders into `main`; may return what stops its background work when it is left.
 * @typedef {(match: RegExpMatchArray) => Promise<(() => void) | null | void>} Page
 */

const main = byId("main");
const nav = byId("nav");
/** @type {(() => void) | null} */
let cleanup = null;

/** @type {[RegExp, Page][]} */
const ROUTES = [
  [/^#\/sessions(?:\?(.*))?$/, (m) => sessionsPage(main, m[1] || "")],
  [/^#\/sessions\/(\d+)$/, (m) => sessionPage(main, Number(m[1]))],
  [/^#\/sessions\/(\d+)\/progress$/, (m) => progressPage(main, Number(m[1]))],
  [/^#\/sessions\/(\d+)\/results(?:\?(.*))?$/, (m) => resultsPage(main, Number(m[1]), m[2] || "")],
  [/^#\/sessions\/(\d+)\/replay$/, (m) => replayPage(main, Number(m[1]))],
  [/^#\/sessions\/(\d+)\/panel(?:\?(.*))?$/, (m) => panelPage(main, Number(m[1]), m[2] || "")],
  [/^#\/sessions\/(\d+)\/discrimination(?:\?(.*))?$/, (m) => discriminationPage(main, Number(m[1]), m[2] || "")],
  [/^#\/sessions\/(\d+)\/staircase$/, (m) => staircasePage(main, Number(m[1]))],
  [/^#\/vehicles$/, () => vehiclesPage(main)],
  [/^#\/sweeps$/, () => sweepsPage(main)],
  [/^#\/sweeps\/(\d+)$/, (m) => sweepPage(main, Number(m[1]))],
];

/**
 * @param {unknown} error
 * @returns {boolean} the API refused the admin token
 */
function refused(error) {
  return error instanceof ApiError && (error.status === 401 || error.status === 403);
}

/** @param {string} [message] why the log-in is asked for again */
function loginPage(message) {
  nav.hidden = true;
  const input = h("input", { id: "token", type: "password", autocomplete: "off", required: true, size: 40 });
  const form = h(
    "form",
    { id: "login", class: "card narrow" },
    h("h1", {}, "Admin log-in"),
    h("p", {}, "Enter the admin token (printed by the server at its first start, or STUDIO_ADMIN_TOKEN). It is kept for this browser tab only."),
    h("label", {}, "Admin token ", input),
    h("button", { type: "submit" }, "Log in"),
    message ? errorBox(new Error(message)) : null,
  );
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    setToken(input.value.trim());
    try {
      await api("/api/sessions");
      if (!location.hash || location.hash === "#/login") location.hash = "#/sessions";
      route();
    } catch (error) {
      clearToken();
      loginPage(refused(error) ? "That is not the admin token." : /** @type {Error} */ (error).message);
    }
  });
  main.replaceChildren(form);
  input.focus();
}

async function route() {
  if (cleanup) {
    cleanup();
    cleanup = null;
  }
  if (!token()) {
    loginPage();
    return;
  }
  nav.hidden = false;
  const hash = location.hash || "#/sessions";
  for (const [pattern, page] of ROUTES) {
    const match = hash.match(pattern);
    if (match) {
      try {
        cleanup = (await page(match)) || null;
      } catch (error) {
        if (refused(error)) {
          clearToken();
          loginPage("The token was refused; log in again.");
          return;
        }
        main.replaceChildren(errorBox(error));
      }
      return;
    }
  }
  location.hash = "#/sessions";
}

byId("logout").addEventListener("click", () => {
  clearToken();
  location.hash = "#/login";
  loginPage();
});
window.addEventListener("hashchange", route);
route();
