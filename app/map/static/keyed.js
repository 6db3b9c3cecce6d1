// A set of map layers keyed by an id in their features, as the pages of a refresh come in: new ones added,
// ones already drawn updated in place, the ones not in the latest answer removed, one selected; and the
// keyboard on them (each layer's element a focusable button). The segments (layers.js) and the road events
// (events.js) are one set each.

/** Layers added per animation frame (the page stays responsive while 10,000 are drawn). */
const ADD_PER_FRAME = 2500;

function nextFrame() {
  return new Promise((r) => requestAnimationFrame(() => r()));
}

export class KeyedLayers {
  /**
   * `group`: the Leaflet layer group they go in; `idOf(feature)`; `create(feature)`: a new layer;
   * `mount(layer)`: after it was added (its element exists: attributes); `update(layer, was)`: the layer's
   * feature has changed from `was` (touch only what changed); `restyle(layer, selected)`.
   */
  constructor({ group, idOf, create, mount, update, restyle }) {
    Object.assign(this, { group, idOf, create, mount, update, restyle });
    this.layers = new Map(); // id -> layer (layer.feature: the GeoJSON feature)
    this.selectedId = null;
  }

  isSelected(id) {
    return id !== null && id === this.selectedId;
  }

  add(f) {
    const id = this.idOf(f);
    const old = this.layers.get(id);
    if (old) { // already drawn: a refresh keeps most of them
      const was = old.feature;
      old.feature = f;
      this.update(old, was);
      return;
    }
    const layer = this.create(f);
    layer.feature = f;
    this.group.addLayer(layer);
    this.layers.set(id, layer);
    this.mount(layer);
  }

  /**
   * Draw one page of an answer, ADD_PER_FRAME layers a frame; each id goes into `seen`. `afterChunk()` runs
   * after each chunk, before the next frame.
   */
  async drawPage(features, seen, signal, afterChunk = () => {}) {
    for (let i = 0; i < features.length; i += ADD_PER_FRAME) {
      if (signal.aborted) return;
      for (const f of features.slice(i, i + ADD_PER_FRAME)) {
        seen.add(this.idOf(f));
        this.add(f);
      }
      afterChunk();
      if (i + ADD_PER_FRAME < features.length) await nextFrame();
    }
  }

  /** Remove the layers whose id is not in `seen` (not in the latest answer). */
  removeStale(seen) {
    for (const [id, layer] of this.layers) {
      if (!seen.has(id)) {
        this.group.removeLayer(layer);
        this.layers.delete(id);
      }
    }
  }

  count() {
    return this.layers.size;
  }

  /** The features drawn now, by id (what the export writes). */
  features() {
    return [...this.layers.values()].map((l) => l.feature)
      .sort((a, b) => (this.idOf(a) < this.idOf(b) ? -1 : 1));
  }

  get(id) {
    return this.layers.get(id);
  }

  /** Mark the layer of `id` selected (null: none). */
  select(id) {
    const prev = this.selectedId !== null && this.layers.get(this.selectedId);
    this.selectedId = id;
    if (prev) this.restyle(prev, false);
    const cur = id !== null && this.layers.get(id);
    if (cur) this.restyle(cur, true);
  }

  /** The selected layer's element (null: none selected, or no longer drawn). */
  selectedElement() {
    const layer = this.selectedId !== null && this.layers.get(this.selectedId);
    return (layer && layer.getElement()) || null;
  }
}

/**
 * The keyboard on the layers of `pane` (each element a focusable button, see KeyedLayers' mount): Enter or
 * Space opens `onOpen(layer)`; Tab onto one out of view pans to it. `layerOf(element)`: its layer or null.
 */
export function bindButtons(map, pane, layerOf, onOpen) {
  const el = map.getPane(pane);
  el.addEventListener('keydown', (e) => {
    const layer = layerOf(e.target);
    if (!layer || (e.key !== 'Enter' && e.key !== ' ')) return;
    e.preventDefault(); // Space would scroll
    e.stopPropagation(); // not Leaflet's keyboard panning/zooming
    onOpen(layer);
  });
  el.addEventListener('focusin', (e) => {
    const layer = layerOf(e.target);
    if (!layer) return;
    e.target.classList.add('hover');
    if (!e.target.matches(':focus-visible')) return; // a click focuses it too: no panning then
    const centre = layer.getCenter ? layer.getCenter() : layer.getLatLng();
    if (!map.getBounds().contains(centre)) map.panTo(centre, { animate: false });
  });
  el.addEventListener('focusout', (e) => e.target.classList?.remove('hover'));
}
