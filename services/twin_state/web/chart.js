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
