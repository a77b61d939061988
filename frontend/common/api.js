// @ts-check
// JSON calls to the studio's REST API with a bearer token, shared by the admin pages and the
// evaluator's page; each page says where its token comes from (apiClient).

/**
 * One field error of a 422 body.
 * @typedef {{ field: string, message: string }} FieldError
 */

/**
 * `method` (GET unless told) and a `body`, sent as JSON.
 * @typedef {{ method?: string, body?: unknown }} RequestOptions
 */

/**
 * @typedef {object} ClientOptions
 * @property {() => string | null} token the bearer token of each request
 * @property {(path: string) => Promise<Response> | null} [prefetched] the response of
 *   `GET path` if the page already requested it, else null
 */

/** An API error: HTTP status, the `detail` sentence and the field errors of a 422. */
export class ApiError extends Error {
  /**
   * @param {number} status
   * @param {string} detail
   * @param {FieldError[]} [errors]
   */
  constructor(status, detail, errors) {
    super(detail);
    this.status = status;
    this.errors = errors || [];
  }
}

/**
 * `api()`, `text()` and `download()` for the pages that authenticate with `token()`.
 * @param {ClientOptions} options
 */
export function apiClient({ token, prefetched = () => null }) {
  /**
   * The response of `path`; an ApiError unless it is a 2xx.
   * @param {string} path
   * @param {RequestOptions} [options]
   */
  async function request(path, { method = "GET", body } = {}) {
    /** @type {Record<string, string>} */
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
      const { detail: said, errors } = /** @type {{ detail?: unknown, errors?: FieldError[] }} */ (data);
      const detail = typeof said === "string" ? said : JSON.stringify(said);
      throw new ApiError(response.status, detail || response.statusText, errors);
    }
    return response;
  }

  /**
   * JSON of `path` (null for 204).
   * @param {string} path
   * @param {RequestOptions} [options]
   * @returns {Promise<any>}
   */
  async function api(path, options = {}) {
    const response = await request(path, options);
    return response.status === 204 ? null : response.json();
  }

  /**
   * The text of `path` (a CSV table).
   * @param {string} path
   * @returns {Promise<string>}
   */
  async function text(path) {
    return (await request(path)).text();
  }

  /**
   * Fetch `path` with the token and save it as `filename` (CSV exports).
   * @param {string} path
   * @param {string} filename
   */
  async function download(path, filename) {
    const blob = await (await request(path)).blob();
    const url = URL.createObjectURL(blob);
    const link = Object.assign(document.createElement("a"), { href: url, download: filename });
    document.body.append(link);
    link.click();
    link.remove();
    setTimeout(() => URL.revokeObjectURL(url), 1000);
  }

  return { api, download, text };
}
