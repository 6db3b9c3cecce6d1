// The bearer token and the API calls of the map page.
//
// The token comes from the URL fragment (#token=..., removed from the address bar at once with
// history.replaceState, so it is neither bookmarked nor sent as a Referer) or from a small form; it is
// kept in this tab's sessionStorage and sent only as an `Authorization: Bearer` header, never in a URL.
// A 401 clears it and asks again; the call is then retried with the new token. A token in a fragment
// opened later in the same tab (hashchange) is adopted the same way (map.js).

const KEY = 'roadahead.token';
/** The token form was closed without a token: do not open it again by itself (see ask()). */
let declined = false;

/**
 * Take `token=` out of the fragment into sessionStorage, keeping anything else there as it was written
 * (e.g. `view=15/57.7/11.9`); true when a token was adopted.
 */
export function adoptFragmentToken() {
  const hash = window.location.hash.replace(/^#/, '');
  if (!hash) return false;
  const parts = hash.split('&');
  const isToken = (part) => new URLSearchParams(part).has('token');
  const found = parts.find(isToken);
  if (found === undefined) return false;
  const token = new URLSearchParams(found).get('token') || '';
  const rest = parts.filter((part) => part && !isToken(part)).join('&');
  history.replaceState(history.state, '', window.location.pathname + window.location.search + (rest ? '#' + rest : ''));
  if (token.trim()) {
    setToken(token.trim());
    return true;
  }
  return false;
}

export function getToken() {
  return sessionStorage.getItem(KEY);
}

export function setToken(token) {
  declined = false;
  sessionStorage.setItem(KEY, token);
  onTokenChange();
}

export function clearToken() {
  sessionStorage.removeItem(KEY);
  onTokenChange();
}

const tokenListeners = [];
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

// Asking for a token: the page supplies the function that opens its form (resolves with the token, or
// rejects when the form is closed without one). One form at a time: every call waiting for a token
// shares it. Once the form was closed without a token, calls needing one fail at once
// (ApiError 401 'no token given') instead of opening it again, until a token is set or
// allowTokenPrompt() is called (the "Token…" button).
let askForToken = async () => { throw new ApiError(401, 'no token given'); };
let pendingAsk = null;
export function setTokenPrompt(fn) {
  askForToken = fn;
}
export function allowTokenPrompt() {
  declined = false;
}
function ask(reason) {
  if (declined) return Promise.reject(new ApiError(401, 'no token given'));
  if (!pendingAsk) {
    pendingAsk = Promise.resolve()
      .then(() => askForToken(reason))
      .then((t) => { setToken(t); return t; },
        (e) => { declined = true; throw e instanceof ApiError ? e : new ApiError(401, 'no token given'); })
      .finally(() => { pendingAsk = null; });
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
    let doc;
    try { doc = text ? JSON.parse(text) : null; } catch { doc = null; } // not JSON: no problem detail
    if (r.status === 401) {
      if (getToken() === token) clearToken();
      await ask('The token was refused (unknown or revoked): enter another one.');
      continue;
    }
    if (!r.ok) throw new ApiError(r.status, (doc && (doc.detail || doc.title)) || r.statusText, doc);
    return doc;
  }
}

/** The page's config (any token: the tile URL it names may carry the tile server's key). */
export async function config() {
  return api('/map/config.json');
}

/**
 * The pages of a listing (`path` with `params`), following `next_cursor` to the end, one answer each; the
 * caller may stop early (a `break` out of `for await`). The segment and event listings page alike.
 */
export async function* pages(path, params, { signal } = {}) {
  let cursor = null;
  do {
    const q = new URLSearchParams(params);
    if (cursor) q.set('cursor', cursor);
    const doc = await api(`${path}?${q}`, { signal });
    yield doc;
    cursor = doc.next_cursor;
  } while (cursor);
}
