// The detail panel of one road event (#event-detail): GET /v1/events/{id}, its kind, severity, size,
// confidence, passes and first/last seen (in the browser's local time), and its detections, newest first,
// DETECTIONS_PAGE at a time ("More…" reads the next page). Opening an event first empties the panel; with
// two quick clicks only the latest event's answer is shown (latest.js, as the segment's panel).

import { api, ApiError } from './api.js';
import { prop } from './detail.js';
import { eventSymbol, selectEvent, selectedEventElement } from './events.js';
import { fmt, fmtLocalTime } from './format.js';
import { latestOnly } from './latest.js';

const $ = (id) => document.getElementById(id);
/** Detections read per request (the API's default page). */
const DETECTIONS_PAGE = 50;

const requests = latestOnly();
let shownId = null, shownDetections = 0;

/** The close button, Escape in the panel, and "More…" under the detections. */
export function initEventDetail() {
  $('event-detail-close').addEventListener('click', closeEventDetail);
  $('event-detail').addEventListener('keydown', (e) => {
    if (e.key === 'Escape') { e.preventDefault(); closeEventDetail(); }
  });
  $('event-detections-more').addEventListener('click', moreDetections);
}

const mm = (m) => fmt(m === null || m === undefined ? m : m * 1000, 0, ' mm');

/** Empty the panel of the previous event. */
function clearEventDetail() {
  $('event-detail-symbol').replaceChildren();
  $('event-detail-kind').textContent = 'Road event';
  for (const id of ['event-detail-props', 'event-detections']) $(id).replaceChildren();
  $('event-detections-more').hidden = true;
  shownDetections = 0;
}

/** Open the panel on event `id` (selected on the map); `focus`: the panel takes the focus. */
export async function openEventDetail(id, { focus = true } = {}) {
  const { signal, current } = requests.start();
  const panel = $('event-detail');
  selectEvent(id);
  clearEventDetail();
  shownId = id;
  panel.hidden = false;
  panel.dataset.state = 'loading';
  panel.dataset.eventId = id;
  $('event-detail-id').textContent = id;
  if (focus) panel.focus();
  try {
    const f = await api(`/v1/events/${encodeURIComponent(id)}?detections_limit=${DETECTIONS_PAGE}`, { signal });
    if (!current()) return;
    renderEventDetail(f);
    panel.dataset.state = 'ready';
  } catch (e) {
    if (e.name === 'AbortError' || !current()) return;
    clearEventDetail();
    panel.dataset.state = 'error';
    prop($('event-detail-props'), 'error', e instanceof ApiError && e.status === 404 ? 'event not found' : e.message);
  }
}

function renderEventDetail(f) {
  const p = f.properties;
  $('event-detail-symbol').replaceChildren(eventSymbol(p.kind, p.severity));
  $('event-detail-kind').textContent = p.kind[0].toUpperCase() + p.kind.slice(1);
  const dl = $('event-detail-props');
  dl.replaceChildren();
  const field = (name, value, key) => { prop(dl, name, value).dataset.field = key; };
  field('kind', p.kind, 'kind');
  field('severity', p.severity, 'severity');
  field(p.kind === 'pothole' ? 'depth' : 'height', mm(p.amplitude_m), 'amplitude_m');
  field('length', fmt(p.length_m, 2, ' m'), 'length_m');
  field('confidence', fmt(p.confidence, 2), 'confidence');
  field('passes detected / over', `${p.passes_detected} / ${p.passes_over}`, 'passes');
  field('vehicles', String(p.vehicles), 'vehicles');
  field('first seen', fmtLocalTime(p.first_seen), 'first_seen');
  field('last seen', fmtLocalTime(p.last_seen), 'last_seen');
  field('status', p.status, 'status');
  field('heading', fmt(p.heading_deg, 1, '°'), 'heading_deg');
  field('segment', p.segment_id || '–', 'segment_id');
  const t = $('event-detections');
  const cap = document.createElement('caption');
  cap.textContent = 'detections, newest first; times local, size in mm, length in m, speed in m/s';
  t.appendChild(cap);
  const head = t.createTHead().insertRow();
  for (const h of ['time', 'kind', 'size', 'length', 'speed', 'pass']) {
    const th = document.createElement('th');
    th.textContent = h;
    head.appendChild(th);
  }
  t.createTBody();
  addDetections(f.detections || []);
}

function addDetections(detections) {
  const body = $('event-detections').tBodies[0];
  for (const d of detections) {
    const r = body.insertRow();
    r.dataset.passId = d.pass_id;
    r.insertCell().textContent = fmtLocalTime(d.detected_at);
    r.insertCell().textContent = d.kind;
    r.insertCell().textContent = fmt(d.amplitude_m * 1000, 0);
    r.insertCell().textContent = fmt(d.length_m, 2);
    r.insertCell().textContent = fmt(d.speed_mps, 1);
    const pass = r.insertCell();
    pass.textContent = `${d.pass_id.slice(0, 8)}…`;
    pass.title = d.pass_id;
  }
  shownDetections += detections.length;
  $('event-detections-more').hidden = detections.length < DETECTIONS_PAGE; // a full page: there may be more
}

/** The next page of the shown event's detections (dropped if another event is opened meanwhile). */
async function moreDetections() {
  const id = shownId;
  const { signal, current } = requests.start();
  $('event-detections-more').disabled = true;
  try {
    const f = await api(`/v1/events/${encodeURIComponent(id)}?detections_limit=${DETECTIONS_PAGE}`
      + `&detections_offset=${shownDetections}`, { signal });
    if (!current() || id !== shownId) return;
    addDetections(f.detections || []);
  } catch (e) {
    if (e.name === 'AbortError' || !current()) return;
    prop($('event-detail-props'), 'error', e.message);
  } finally {
    $('event-detections-more').disabled = false;
  }
}

/** Close the panel; the focus goes back to the event's marker when it was in the panel. */
export function closeEventDetail() {
  requests.cancel();
  const panel = $('event-detail');
  const hadFocus = panel.contains(document.activeElement);
  const back = selectedEventElement();
  panel.hidden = true;
  shownId = null;
  selectEvent(null);
  if (hadFocus && back) back.focus({ preventScroll: true }); // back to the marker
}
