// Human units in the browser, SI in the API (architecture.md "Units"). Each unit is a factor to SI:
// value_si = value_shown * factor.

export const UNITS = {
  mm: { label: 'mm', factor: 1e-3 },
  cm: { label: 'cm', factor: 1e-2 },
  cm_s: { label: 'cm/s', factor: 1e-2 },
  mm_s: { label: 'mm/s', factor: 1e-3 },
  pa_s: { label: 'Pa·s', factor: 1 },
  kg_m3: { label: 'kg/m³', factor: 1 },
  mn_m: { label: 'mN/m', factor: 1e-3 },
  // 1 mL/min = 1e-6 m³ / 60 s.
  ml_min: { label: 'mL/min', factor: 1e-6 / 60 },
  s: { label: 's', factor: 1 },
  rad_s: { label: 'rad/s', factor: 1 },
  none: { label: '', factor: 1 },
};

/** Shown value -> SI, rounded to 12 significant digits so that 0.1 cm gives 0.001 m, not 0.0010000000000000002. */
export function toSI(value, unit) {
  return Number((value * UNITS[unit].factor).toPrecision(12));
}

/** SI -> shown value, rounded for display. */
export function fromSI(value, unit) {
  return Number((value / UNITS[unit].factor).toPrecision(6));
}

export const mm = (m, digits = 1) => `${(m * 1e3).toFixed(digits)} mm`;

/** A length in metres, in mm below 10 cm and cm above. */
export function length(m) {
  if (!Number.isFinite(m)) return '—';
  return Math.abs(m) < 0.1 ? `${(m * 1e3).toPrecision(3)} mm` : `${(m * 100).toPrecision(3)} cm`;
}

export function number(x, digits = 3) {
  if (x === null || x === undefined || !Number.isFinite(Number(x))) return '—';
  const v = Number(x);
  if (v !== 0 && (Math.abs(v) < 1e-3 || Math.abs(v) >= 1e5)) return v.toExponential(digits - 1);
  return Number(v.toPrecision(digits)).toString();
}

export function duration(seconds) {
  if (!Number.isFinite(seconds) || seconds < 0) return '—';
  if (seconds < 60) return `${Math.round(seconds)} s`;
  if (seconds < 3600) return `${Math.floor(seconds / 60)} min ${Math.round(seconds % 60)} s`;
  return `${Math.floor(seconds / 3600)} h ${Math.round((seconds % 3600) / 60)} min`;
}

/** "3 min ago" from an RFC 3339 timestamp (or unix seconds). */
export function age(ts, now = Date.now()) {
  const t = parseTime(ts);
  if (t === null) return '—';
  const s = Math.max(0, (now - t) / 1000);
  if (s < 45) return `${Math.round(s)} s ago`;
  if (s < 3600) return `${Math.round(s / 60)} min ago`;
  if (s < 86400) return `${Math.round(s / 3600)} h ago`;
  return `${Math.round(s / 86400)} d ago`;
}

export function parseTime(ts) {
  if (ts === null || ts === undefined || ts === '') return null;
  if (typeof ts === 'number') return ts < 1e12 ? ts * 1000 : ts;
  const t = Date.parse(ts);
  return Number.isNaN(t) ? null : t;
}

export function timestamp(ts) {
  const t = parseTime(ts);
  return t === null ? '—' : new Date(t).toLocaleString();
}
