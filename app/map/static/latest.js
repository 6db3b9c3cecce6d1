// Only the latest of a series of requests counts (a refresh, a detail panel's answer): each start() aborts
// the one before, and its current() is false once a later one started or cancel() was called, whatever
// order the answers come in. refresh.js, detail.js and eventdetail.js use one each.

/** A series of requests of which only the latest counts. */
export function latestOnly() {
  let controller = null, seq = 0;
  return {
    /** Abort the previous request; `{ signal, current, abort }` of the new one (abort: this one only). */
    start() {
      if (controller) controller.abort();
      controller = new AbortController();
      const mine = ++seq;
      const { signal } = controller;
      const own = controller;
      return { signal, current: () => mine === seq && !signal.aborted, abort: () => own.abort() };
    },
    /** Abort the running request: nothing started so far is current any more. */
    cancel() {
      if (controller) controller.abort();
      seq += 1;
    },
  };
}
