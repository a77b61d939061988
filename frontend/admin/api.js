// The admin token (kept in sessionStorage for this tab) and JSON calls to the studio's REST API.

const TOKEN_KEY = "studio.adminToken";
const INVITES_KEY = "studio.invites.";

export function token() {
  return sessionStorage.getItem(TOKEN_KEY);
}

export function setToken(value) {
  sessionStorage.setItem(TOKEN_KEY, value);
}

export function clearToken() {
  sessionStorage.removeItem(TOKEN_KEY);
}

/** An API error: HTTP status, the `detail` sentence and the field errors of a 422. */
export class ApiError extends Error {
  constructor(status, detail, errors) {
    super(detail);
    this.status = status;
    this.errors = errors || [];
  }
}

/** The response of `GET path` if admin.html already requested it while the page loaded
 * (window.studioPrefetch); taken once, so later calls fetch fresh data. */
function prefetched(path) {
  const early = window.studioPrefetch;
  if (!early || early.path !== path) return null;
  window.studioPrefetch = null;
  return early.response;
}

async function request(path, { method = "GET", body } = {}) {
  const headers = { Authorization: `Bearer ${token() || ""}` };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const early = method === "GET" ? prefetched(path) : null;
  const response = await (early ||
    fetch(path, {
      method,
      headers,
      body: body === undefined ? undefined : JSON.stringify(body),
    }));
  if (!response.ok) {
    let data = {};
    try {
      data = await response.json();
    } catch {
      data = { detail: response.statusText };
    }
    const detail = typeof data.detail === "string" ? data.detail : JSON.stringify(data.detail);
    throw new ApiError(response.status, detail || response.statusText, data.errors);
  }
  return response;
}

/** JSON of `path` (null for 204). */
export async function api(path, options = {}) {
  const response = await request(path, options);
  return response.status === 204 ? null : response.json();
}

/** Fetch `path` with the token and save it as `filename` (CSV exports). */
export async function download(path, filename) {
  const blob = await (await request(path)).blob();
  const url = URL.createObjectURL(blob);
  const link = Object.assign(document.createElement("a"), { href: url, download: filename });
  document.body.append(link);
  link.click();
  link.remove();
  setTimeout(() => URL.revokeObjectURL(url), 1000);
}

/** Invite links shown at creation, kept for this tab so they can be copied again. */
export function rememberInvites(sessionId, invites) {
  sessionStorage.setItem(INVITES_KEY + sessionId, JSON.stringify(invites));
}

export function rememberedInvites(sessionId) {
  const text = sessionStorage.getItem(INVITES_KEY + sessionId);
  return text ? JSON.parse(text) : [];
}
