// A small G-code reader for the browser test: words per line, comments dropped, and the checks a
// printer would care about first (units, positioning mode, finite coordinates, moves on the bed).

/** Lines as {line, code, words: {X: 1.5, ...}, comment}; blank and comment-only lines keep their comment. */
export function parseGcode(text) {
  const out = [];
  text.split(/\r?\n/).forEach((raw, i) => {
    const semi = raw.indexOf(';');
    const comment = semi >= 0 ? raw.slice(semi + 1).trim() : '';
    const body = (semi >= 0 ? raw.slice(0, semi) : raw).replace(/\([^)]*\)/g, '').trim();
    const words = {};
    let code = null;
    for (const m of body.matchAll(/([A-Za-z])\s*([-+]?[0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?|\S*)/g)) {
      const letter = m[1].toUpperCase();
      if ((letter === 'G' || letter === 'M') && code === null) code = `${letter}${Number(m[2])}`;
      else words[letter] = m[2] === '' ? NaN : Number(m[2]);
    }
    out.push({ line: i + 1, code, words, comment, raw });
  });
  return out;
}

/**
 * The bed from a header comment such as "; bed: 220 x 220 mm" or "; bed_size_mm = 220, 220";
 * null when the file does not say.
 */
export function bedFromComments(lines) {
  for (const { comment } of lines) {
    const m = /^bed[^0-9]*([0-9.]+)\s*(?:x|×|,)\s*([0-9.]+)(?:\s*(?:x|×|,)\s*([0-9.]+))?/i.exec(comment);
    if (m) return m[3] ? [Number(m[1]), Number(m[2]), Number(m[3])] : [Number(m[1]), Number(m[2])];
  }
  return null;
}

/**
 * {problems, moves, extrudeOnly, bed}: G21 (mm) and G90 (absolute) before the first move; every
 * G1 that moves carries finite numeric X and Y (a G1 with only E/F words dispenses in place and is
 * counted apart); every position within [0, bed] on X, Y and Z (the bed from a header comment,
 * else `defaultBedMm`, which is pattern::gcode's default profile: 220 x 220 x 100 mm); and the
 * header's "bbox_mm:" comment, when present, holds every X/Y move.
 */
export function checkGcode(lines, { defaultBedMm = [220, 220, 100] } = {}) {
  const problems = [];
  const bed = bedFromComments(lines) ?? defaultBedMm;
  const firstMove = lines.findIndex((l) => l.code === 'G1' || l.code === 'G0');
  const before = firstMove < 0 ? lines : lines.slice(0, firstMove);
  if (!before.some((l) => l.code === 'G21')) problems.push('no G21 (millimetres) before the first move');
  if (!before.some((l) => l.code === 'G90')) problems.push('no G90 (absolute positioning) before the first move');
  const bboxLine = lines.find((l) => /^bbox_mm:/i.test(l.comment));
  const bbox = bboxLine ? Object.fromEntries([...bboxLine.comment.matchAll(/(MIN|MAX)([XYZ])=([-0-9.e]+)/gi)].map((m) => [`${m[1].toUpperCase()}${m[2].toUpperCase()}`, Number(m[3])])) : null;
  let moves = 0;
  let extrudeOnly = 0;
  for (const l of lines) {
    if (l.code !== 'G1' && l.code !== 'G0') continue;
    for (const [k, v] of Object.entries(l.words)) {
      if (!Number.isFinite(v)) problems.push(`line ${l.line}: ${k} is not a number: ${l.raw}`);
    }
    const w = l.words;
    if (l.code === 'G1') {
      const moving = ['X', 'Y', 'Z', 'A', 'B'].some((k) => k in w);
      if (!moving && 'E' in w) extrudeOnly++;
      else {
        moves++;
        if (!Number.isFinite(w.X) || !Number.isFinite(w.Y)) problems.push(`line ${l.line}: G1 without numeric X and Y: ${l.raw}`);
      }
    }
    ['X', 'Y', 'Z'].forEach((axis, i) => {
      const v = w[axis];
      if (bed[i] !== undefined && Number.isFinite(v) && (v < 0 || v > bed[i])) problems.push(`line ${l.line}: ${axis}${v} is off the ${bed.join(' x ')} mm bed`);
      if (bbox && axis !== 'Z' && Number.isFinite(v) && l.code === 'G1'
        && (v < bbox[`MIN${axis}`] - 0.01 || v > bbox[`MAX${axis}`] + 0.01)) problems.push(`line ${l.line}: ${axis}${v} is outside the header's bbox`);
    });
    if (problems.length > 20) break;
  }
  return { problems, moves, extrudeOnly, bed };
}
