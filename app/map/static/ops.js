// The operators' view: batches by status (GET /v1/batches), the failed ones with their error, and
// reprocessing (POST /v1/batches/{id}/reprocess, admin). A viewer token gets 403: "needs an admin token".
// The Reprocess button shows only for an admin token (the role /map/session reported); a 409 (the batch
// is done or being processed by now) is shown and the list reloaded.

import { api, ApiError } from './api.js';

const STATUSES = ['queued', 'processing', 'done', 'failed'];
const $ = (id) => document.getElementById(id);

let cursor = null;
let seq = 0;
let role = null;

export function setRole(r) {
  const changed = r !== role;
  role = r;
  if (changed && !$('ops-view').hidden) load(); // the buttons follow the role
}

function cell(tr, text, cls) {
  const td = document.createElement('td');
  td.textContent = text === null || text === undefined ? '' : String(text);
  if (cls) td.className = cls;
  tr.appendChild(td);
  return td;
}

function short(id) {
  return id && id.length > 13 ? `${id.slice(0, 8)}…` : id;
}

function time(t) {
  return t ? t.replace('T', ' ').replace(/\.\d+/, '').replace('Z', ' Z') : '';
}

function message(text, kind) {
  const m = $('ops-message');
  m.textContent = text || '';
  m.dataset.kind = kind || '';
}

function renderCounts(counts) {
  const box = $('ops-counts');
  box.replaceChildren();
  for (const s of STATUSES) {
    const b = document.createElement('button');
    b.type = 'button';
    b.className = `count status-${s}`;
    b.dataset.status = s;
    b.textContent = `${s} ${counts && counts[s] !== undefined ? counts[s] : '–'}`;
    b.addEventListener('click', () => { $('ops-status').value = s; load(); });
    box.appendChild(b);
  }
}

function row(b) {
  const tr = document.createElement('tr');
  tr.dataset.batchId = b.batch_id;
  tr.dataset.status = b.status;
  const id = cell(tr, short(b.batch_id), 'mono');
  id.title = b.batch_id;
  cell(tr, b.trip_id, 'mono');
  cell(tr, b.seq, 'num');
  const v = cell(tr, short(b.vehicle_id), 'mono');
  v.title = b.vehicle_id || '';
  cell(tr, b.status, `status status-${b.status}`);
  cell(tr, b.attempts, 'num');
  cell(tr, time(b.received_at));
  cell(tr, time(b.processed_at));
  // a batch queued again after a transient failure: when it is tried next, and why the last try failed
  const retry = b.next_attempt_at ? `retry at ${time(b.next_attempt_at)}: ${b.last_error || ''}` : null;
  cell(tr, b.error || retry, 'error');
  const act = cell(tr, '');
  if (b.status === 'failed' && role === 'admin') {
    const btn = document.createElement('button');
    btn.type = 'button';
    btn.className = 'reprocess';
    btn.textContent = 'Reprocess';
    btn.addEventListener('click', () => reprocess(b.batch_id, tr, btn));
    act.appendChild(btn);
  }
  return tr;
}

async function reprocess(batchId, tr, btn) {
  btn.disabled = true;
  try {
    const out = await api(`/v1/batches/${encodeURIComponent(batchId)}/reprocess`, { method: 'POST' });
    tr.dataset.status = out.status;
    tr.querySelector('.status').textContent = out.status;
    tr.querySelector('.status').className = `status status-${out.status}`;
    btn.remove();
    message(`batch ${batchId} queued for processing again`, 'ok');
  } catch (e) {
    btn.disabled = false;
    if (e instanceof ApiError && e.status === 403) message('Reprocessing needs an admin token.', 'error');
    else if (e instanceof ApiError && e.status === 409) { // done or being processed by now: show where it is
      await load();
      message(`not reprocessed: ${e.detail}`, 'error');
    } else message(`reprocess failed: ${e.message}`, 'error');
  }
}

/** Load the first page (or, with `more`, the next one) for the chosen status. */
export async function load({ more = false } = {}) {
  if (more && !cursor) return; // nothing more (or a new list is loading: its cursor is not known yet)
  const mine = ++seq; // a newer load (another status chosen, or More again) wins: its page is never appended
  const tbody = $('ops-table').querySelector('tbody');
  const status = $('ops-status').value;
  const params = new URLSearchParams({ limit: '100' });
  if (status) params.set('status', status);
  if (more) params.set('cursor', cursor);
  // until this page is in: no cursor, no More (a click would page the old list)
  cursor = null;
  $('ops-more').hidden = true;
  const view = $('ops-view');
  view.dataset.state = 'loading';
  delete view.dataset.denied;
  try {
    const doc = await api(`/v1/batches?${params}`);
    if (mine !== seq) return;
    if (!more) tbody.replaceChildren();
    renderCounts(doc.counts);
    for (const b of doc.batches || []) tbody.appendChild(row(b));
    cursor = doc.next_cursor || null;
    $('ops-more').hidden = !cursor;
    $('ops-table').hidden = false;
    const n = tbody.children.length;
    message(n ? `${n} ${status || ''} batch${n === 1 ? '' : 'es'}${cursor ? ' (more to load)' : ''}`
      : `no ${status || ''} batches`, 'info');
  } catch (e) {
    if (mine !== seq) return;
    tbody.replaceChildren();
    renderCounts(null);
    $('ops-more').hidden = true;
    if (e instanceof ApiError && e.status === 403) {
      message('The operators\' view needs an admin token (a vehicle token sees only its own batches).', 'error');
      view.dataset.denied = 'true';
    } else if (e instanceof ApiError && (e.status === 404 || e.status === 405)) {
      message('This server does not list batches (GET /v1/batches) yet.', 'error');
    } else {
      message(`could not load the batches: ${e.message}`, 'error');
    }
  } finally {
    if (mine === seq) view.dataset.state = 'ready';
  }
}

export function init() {
  renderCounts(null);
  $('ops-status').addEventListener('change', () => load());
  $('ops-refresh').addEventListener('click', () => load());
  $('ops-more').addEventListener('click', () => load({ more: true }));
}
