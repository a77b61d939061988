// @ts-check
// The admin pages' side of the REST API: the admin token and the invite links, kept in
// sessionStorage for this tab, and api()/text()/download() sent with the admin token.

import { apiClient } from "../common/api.js";

const TOKEN_KEY = "studio.adminToken"; // also read by the inline script of admin.html
const INVITES_KEY = "studio.invites.";

/**
 * An invite link as the API issues it.
 * @typedef {{ evaluator_id: number, name: string, token: string, url: string }} Invite
 */

/** @returns {string | null} */
export function token() {
  return sessionStorage.getItem(TOKEN_KEY);
}

/** @param {string} value */
export function setToken(value) {
  sessionStorage.setItem(TOKEN_KEY, value);
}

export function clearToken() {
  sessionStorage.removeItem(TOKEN_KEY);
}

/**
 * The response of `GET path` if admin.html already requested it while the page loaded
 * (window.studioPrefetch); taken once, so later calls fetch fresh data.
 * @param {string} path
 */
function prefetched(path) {
  const early = window.studioPrefetch;
  if (!early || early.path !== path) return null;
  window.studioPrefetch = null;
  return early.response;
}

export const { api, download, text } = apiClient({ token, prefetched });

/**
 * Invite links shown at creation, kept for this tab so they can be copied again.
 * @param {number} sessionId
 * @param {Invite[]} invites
 */
export function rememberInvites(sessionId, invites) {
  sessionStorage.setItem(INVITES_KEY + sessionId, JSON.stringify(invites));
}

/**
 * @param {number} sessionId
 * @returns {Invite[]}
 */
export function rememberedInvites(sessionId) {
  const text = sessionStorage.getItem(INVITES_KEY + sessionId);
  return text ? JSON.parse(text) : [];
}
