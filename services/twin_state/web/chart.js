// The latency chart's vertical scale, apart from the drawing so that it can be tested alone.
// The top follows the bulk of what is on the chart (its 95th percentile, with headroom), so
// one start-up spike neither fixes the scale nor flattens every other line to zero; values
// above the top are drawn clipped at the top edge.
export function chartScale(values, { floor = 10, quantile = 0.95, headroom = 1.25 } = {}) {
  const xs = values.filter((x) => x !== null && Number.isFinite(x)).sort((a, b) => a - b);
  if (!xs.length) return { lo: 0, hi: floor, clipped: 0 };
  const lo = Math.min(0, xs[0]);
  const q = xs[Math.min(xs.length - 1, Math.floor(quantile * (xs.length - 1)))];
  const hi = Math.max(floor, lo + 1, q * headroom);
  return { lo, hi, clipped: xs.filter((x) => x > hi).length };
}

// The display lag: how long a *new* glove sample took from being sensed to being shown on this
// page (same-host clocks). A state that shows no new sample (the hand frozen, the glove still
// or silent, a sample re-sent or deduplicated with its old sense time, a state that changed
// only the arm or the prediction) has no display lag: `observe` returns null, and the chart
// leaves a gap instead of a line that grows with the time since the last sample. "New" means a
// different seq *and* a later sense time than the last one charted for this glove. The first
// state after the page (re)loads or the glove changes is only the baseline: it may be a state
// from long ago.
export class DisplayLag {
  constructor() {
    this.glove = null;
    this.seq = null;
    this.senseNs = null;
    this.lastMs = null; // the last lag charted
    this.lastAt = null; // when (the page's clock, ms) that sample was shown
  }

  observe(hand, nowMs) {
    if (!hand || hand.real_seq == null || !hand.real_t_sense_ns) return null;
    const t = hand.real_t_sense_ns;
    if (hand.glove !== this.glove || this.senseNs === null) {
      this.glove = hand.glove; this.seq = hand.real_seq; this.senseNs = t;
      this.lastMs = null; this.lastAt = nowMs;
      return null;
    }
    if (hand.real_seq === this.seq || t <= this.senseNs) return null;
    this.seq = hand.real_seq; this.senseNs = t;
    this.lastMs = nowMs - t / 1e6; this.lastAt = nowMs;
    return this.lastMs;
  }

  // What the page says beside the chart: the last lag, and how long no new sample came.
  describe(nowMs, staleAfterMs = 500) {
    if (this.lastAt === null) return "display lag: – (no glove sample yet)";
    const last = this.lastMs === null ? "–" : `${this.lastMs.toFixed(0)} ms`;
    const idle = nowMs - this.lastAt;
    if (idle < staleAfterMs) return `display lag: ${last} (new sample sensed → shown)`;
    return `display lag: ${last}, held: no new sample for ${(idle / 1000).toFixed(1)} s`;
  }
}
