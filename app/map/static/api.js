// The bearer token and the API calls of the map page.
//
// The token comes from the URL fragment (#token=..., removed from the address bar at once with
// history.replaceState, so it is neither bookmarked nor sent as a Referer) or from a small form; it is
// kept in this tab's sessionStorage and sent only as an `Authorization: Bearer` header, never in a URL.
// A 401 clears it and asks again; the call is then retried with the new token.

const KEY = 'roadahead.token';

/** Take `token=` out of the fragment (keeping anything else there) into sessionStorage. */
export function adoptFragmentToken() {
  const hash = window.location.hash.replace(/^#/, '');
  if (!hash) return false;
  const params = new URLSearchParams(hash);
  const token = params.get('token');
  if (token === null) return false;
  params.delete('token');
  const rest = params.toString();
  history.replaceState(history.state, '', window.location.pathname + window.location.search + (rest ? '#' + rest : ''));
  if (token.trim()) {
    sessionStorage.setItem(KEY, token.trim());
    return true;
  }
  return false;
}

export function getToken() {
  return sessionStorage.getItem(KEY);
}

export function setToken(token) {
  sessionStorage.setItem(KEY, token);
  onTokenChange();
}

export function clearToken() {
  sessionStorage.removeItem(KEY);
  onTokenChange();
}

let tokenListeners = [];
export function onToken(fn) {
  tokenListeners.push(fn);
}
function onTokenChange() {
  for (const fn of tokenListeners) fn(getToken());
}

/** An HTTP error with the problem document's detail (RFC 9457) when there is one. */
export class ApiError extends Error {
  constructor(status, detail, body) {
    super(`${status}: ${detail}`);
    this.status = status;
    this.detail = detail;
    this.body = body;
  }
}

// Asking for a token: the page supplies the function that opens its form (resolves with the token).
let askForToken = async () => { throw new ApiError(401, 'no token'); };
let pendingAsk = null;
export function setTokenPrompt(fn) {
  askForToken = fn;
}
function ask(reason) {
  if (!pendingAsk) {
    pendingAsk = askForToken(reason).then((t) => { setToken(t); return t; }).finally(() => { pendingAsk = null; });
  }
  return pendingAsk;
}

/** Counters for the benchmark and the tests: requests made and bytes of JSON received. */
export const stats = { requests: 0, bytes: 0 };

/**
 * A JSON call to the API with the bearer header. `path` carries the query (never a token).
 * 401: the token is dropped and asked for again, then the call is retried (once per new token).
 */
export async function api(path, { method = 'GET', body, signal } = {}) {
  for (;;) {
    let token = getToken();
    if (!token) token = await ask('This page reads the v1 API with a token (viewer, vehicle or admin).');
    const headers = { Authorization: `Bearer ${token}`, Accept: 'application/json' };
    if (body !== undefined) headers['Content-Type'] = 'application/json';
    stats.requests += 1;
    const r = await fetch(path, {
      method, headers, signal, body: body === undefined ? undefined : JSON.stringify(body),
      credentials: 'omit', cache: 'no-store', referrerPolicy: 'no-referrer',
    });
    const text = await r.text();
    stats.bytes += text.length;
    let doc = null;
    try { doc = text ? JSON.parse(text) : null; } catch (_e) { doc = null; }
    if (r.status === 401) {
      if (getToken() === token) clearToken();
      await ask('The token was refused (unknown or revoked): enter another one.');
      continue;
    }
    if (!r.ok) throw new ApiError(r.status, (doc && (doc.detail || doc.title)) || r.statusText, doc);
    return doc;
  }
}

/** The open config (no token). */
export async function config() {
  const r = await fetch('/map/config.json', { credentials: 'omit', cache: 'no-store' });
  if (!r.ok) throw new ApiError(r.status, r.statusText);
  return r.json();
}
