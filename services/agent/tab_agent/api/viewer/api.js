// Calls of the public agent API, resolved against the API root this page was served from (relative URLs only,
// so the viewer also works behind a path prefix).
//
// A secure-mode API wants `Authorization: Bearer <key>` on every call. The user types the key once per browser
// tab (kept in sessionStorage: gone when the tab closes, never in a URL, a cookie or a log); every fetch here
// sends it. Pictures and downloads are fetched the same way and shown from blob: URLs, because <img src> and
// <a href> cannot send headers; the job page follows its events with fetch too (followEvents), because
// EventSource cannot either. In open mode no key is asked for.
export const root = new URL(document.querySelector('meta[name="api-root"]').content, location.href);
const KEY = 'tab.apiKey';

export function url(path) {
  return new URL(path.replace(/^\//, ''), root).href;
}

export function authHeaders(headers = {}) {
  const key = sessionStorage.getItem(KEY);
  return key ? { ...headers, Authorization: `Bearer ${key}` } : { ...headers };
}

/** The API refused the key (or there is none): the page shows the key form and stops. */
export class KeyRequired extends Error {}

/** The error of a failed response: its envelope's message; a 401 also brings up the key form. */
export async function failure(response) {
  let message = `${response.status}`;
  try { message = (await response.json()).error.message; } catch { /* not the error envelope */ }
  if (response.status === 401) {
    askForKey(message);
    return new KeyRequired(message);
  }
  return new Error(message);
}

export async function request(path, headers = {}) {
  const response = await fetch(url(path), { headers: authHeaders(headers) });
  if (!response.ok) throw await failure(response);
  return response;
}

export async function getJSON(path) {
  return (await request(path, { Accept: 'application/json' })).json();
}

/** A blob: URL of `path`'s body, for an <img> or a download. */
export async function objectURL(path) {
  return URL.createObjectURL(await (await request(path)).blob());
}

/** A picture of the API, shown once it has loaded and decoded. */
export async function picture(path, alt) {
  const img = el('img', { src: await objectURL(path), alt });
  await img.decode();
  return img;
}

/** A link that downloads `path` with the key (its href stays the real URL, for copying). */
export function downloadLink(path, label, filename = path.split('/').pop()) {
  const link = el('a', { href: url(path), download: filename }, label);
  link.addEventListener('click', async (event) => {
    event.preventDefault();
    try {
      const blob = await objectURL(path);
      const save = el('a', { href: blob, download: filename });
      save.click();
      setTimeout(() => URL.revokeObjectURL(blob), 60000);
    } catch (err) {
      link.title = `download failed: ${err.message}`;
    }
  });
  return link;
}

function keyControls() {
  let box = document.getElementById('api-key-box');
  if (!box) {
    box = el('span', { id: 'api-key-box', class: 'key' });
    document.querySelector('header').append(box);
  }
  return box;
}

/** The form that asks for an API key (after a 401); submitting it stores the key and reloads the page. */
export function askForKey(reason) {
  const input = el('input', { id: 'api-key', type: 'password', autocomplete: 'off', placeholder: 'tab_...',
    'aria-label': 'API key' });
  const form = el('form', { id: 'api-key-form' }, el('span', { class: 'muted' }, `${reason}: `), input,
    el('button', { type: 'submit' }, 'use key'));
  form.addEventListener('submit', (event) => {
    event.preventDefault();
    const key = input.value.trim();
    if (!key) return;
    sessionStorage.setItem(KEY, key);
    location.reload();
  });
  keyControls().replaceChildren(form);
  input.focus();
}

function showForgetKey() {
  if (!sessionStorage.getItem(KEY)) return;
  const forget = el('button', { id: 'forget-key', type: 'button', title: 'remove the API key from this tab' },
    'forget key');
  forget.addEventListener('click', () => { sessionStorage.removeItem(KEY); location.reload(); });
  keyControls().replaceChildren(forget);
}

export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs)) {
    if (key === 'class') node.className = value; else node.setAttribute(key, value);
  }
  for (const child of children) node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  return node;
}

export const fmt = (values, digits = 3) => values.map((v) => Number(v).toFixed(digits)).join(', ');

showForgetKey();
