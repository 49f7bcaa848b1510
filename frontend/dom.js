// A tiny element builder: h('p', {class: 'x'}, 'text', child). Attributes starting with "on"
// become listeners; `hidden`/`disabled`/... true/false toggle boolean attributes.

export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs ?? {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k.startsWith('on') && typeof v === 'function') el.addEventListener(k.slice(2).toLowerCase(), v);
    else if (k === 'dataset') Object.assign(el.dataset, v);
    else if (v === true) el.setAttribute(k, '');
    else el.setAttribute(k, String(v));
  }
  append(el, children);
  return el;
}

function append(el, children) {
  for (const c of children) {
    if (c === null || c === undefined || c === false) continue;
    if (Array.isArray(c)) append(el, c);
    else el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
}

/** A state badge: a coloured label whose text is the state itself. */
export function badge(state) {
  return h('span', { class: `badge state-${state}`, 'data-state': state }, state);
}

let uid = 0;
export const nextId = (prefix) => `${prefix}-${++uid}`;
