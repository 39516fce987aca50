// The job page: follows the job's event stream (stages, progress), then draws its result, pictures, 3D view,
// trace, accounting and artifacts. `document.body.dataset.ready` becomes "true" once everything is drawn, "key"
// when the API wants an API key (the key form is shown), "error" otherwise.
import { fetchEventSource } from '@microsoft/fetch-event-source';
import { KeyRequired, authHeaders, downloadLink, el, failure, fmt, getJSON, picture, url } from './api.js';
import { drawScene } from './scene3d.js';

const jobId = decodeURIComponent(location.pathname.split('/').filter(Boolean).pop());
const $ = (id) => document.getElementById(id);
let lastStage = null;

function setProgress(value) {
  $('progress').style.width = `${Math.round(value * 100)}%`;
}

function addStage(event) {
  const progress = event.data.progress;
  if (progress === undefined) return;
  if (lastStage) lastStage.classList.remove('current');
  lastStage = el('li', { 'data-stage': event.stage, 'data-progress': progress, class: 'current' },
    `${event.stage} `, el('span', { class: 'muted' }, `${Math.round(progress * 100)}%`));
  $('stages').append(lastStage);
  $('stage').textContent = event.stage;
  setProgress(progress);
}

/** A refusal that reconnecting cannot fix (4xx); anything else (a dropped link, a 503) is retried. */
class Refused extends Error {}

// fetch-based, so the stream carries the API key; it resumes after a dropped connection with Last-Event-ID.
function follow(links) {
  const done = new AbortController();
  return fetchEventSource(url(links.events), {
    headers: authHeaders(),
    signal: done.signal,
    openWhenHidden: true,
    async onopen(response) {
      if (response.ok) return;
      const error = await failure(response);
      throw response.status < 500 && !(error instanceof KeyRequired) ? new Refused(error.message) : error;
    },
    onmessage(m) {
      const event = JSON.parse(m.data);
      if (m.event === 'stage') addStage(event);
      if (m.event === 'progress') setProgress(event.data.progress);
      if (m.event !== 'status') return;
      $('status').textContent = event.data.status;
      $('status').className = `status ${event.data.status}`;
      if (event.message) $('message').textContent = event.message;
      if (event.data.terminal) done.abort();
    },
    onerror(err) {
      if (err instanceof Refused || err instanceof KeyRequired) throw err;
      return 1000;
    },
  });
}

function showResult(job) {
  const res = job.result;
  if (!res) {
    $('message').textContent = job.error ? `${job.error.code}: ${job.error.message}` : `job ${job.status}`;
    return;
  }
  setProgress(1);
  if (lastStage) lastStage.classList.remove('current');
  $('box-center').textContent = fmt(res.aabb.center);
  $('box-size').textContent = fmt(res.aabb.size);
  $('confidence').textContent = res.confidence.toFixed(3);
  $('num-points').textContent = res.num_points;
  $('reference').textContent = `frame ${res.reference_frame ?? '–'}, mark ${res.mark_id ?? '–'}`;
  $('fallbacks').textContent = res.fallbacks.length ? res.fallbacks.join(', ') : 'none';
  const names = { 'target.ply': 'target cloud (PLY, colour)', 'box.ply': 'box mesh (PLY)',
                  'scanrefer.json': 'ScanRefer prediction' };
  $('exports').replaceChildren('Download: ', ...Object.entries(job.links.exports).flatMap(([name, href], i) => [
    i ? ' · ' : '', downloadLink(href, names[name] ?? name, `${job.job_id}_${name}`)]));
}

// One picture that fails to load is noted under it; the rest of the page still draws.
async function showPictures(job) {
  const views = [['marks_view', 'marks-view'], ['reference_view', 'reference-view'], ['box_views', 'box-views']];
  await Promise.all(views.map(async ([key, id]) => {
    const href = job.links.result_artifacts[key];
    if (!href) return;
    try {
      $(id).prepend(await picture(href, key));
    } catch (err) {
      $(id).append(el('p', { class: 'muted' }, `picture not loaded: ${err.message}`));
    }
  }));
}

function showAccounting(job) {
  const acc = job.accounting;
  const rows = [
    ['VLM calls', acc.vlm.model_calls], ['VLM images', acc.vlm.images],
    ['VLM tokens', acc.vlm.prompt_tokens + acc.vlm.completion_tokens],
    ['vision frames (not cached)', acc.vision.frames - acc.vision.cache_hits], ['vision calls', acc.vision.model_calls],
    ['geometry calls', acc.geometry_calls], ['sequential model rounds', acc.critical_path_rounds],
    ['wall seconds', job.timings.total ?? '–'], ['queue wait seconds', job.timings.queue_wait ?? '–'],
  ];
  $('accounting').tBodies[0].replaceChildren(...rows.map(([k, v]) => el('tr', {}, el('th', {}, k), el('td', {}, v))));
}

async function showTrace(job) {
  const href = job.links.result_artifacts.trace;
  if (!href) return;
  const trace = await getJSON(href);
  $('trace').tBodies[0].replaceChildren(...trace.steps.map((s) => el('tr', { 'data-step': s.step },
    el('td', {}, s.step), el('td', {}, s.thought), el('td', {}, el('code', {}, s.action)),
    el('td', {}, el('pre', {}, JSON.stringify(s.error ? { error: s.error } : s.observation, null, 1))))));
}

async function showArtifacts(job) {
  const list = await getJSON(job.links.artifacts);
  $('artifacts').replaceChildren(...list.data.map((a) => el('li', {},
    downloadLink(`${job.links.artifacts}/${a.name}`, a.name), el('span', { class: 'muted' },
      ` ${(a.size_bytes / 1024).toFixed(1)} KiB`))));
}

async function main() {
  let job = await getJSON(`/v1/jobs/${encodeURIComponent(jobId)}`);
  $('title').textContent = `job ${job.job_id.slice(0, 12)}`;
  $('query').textContent = `“${job.query}” in ${job.scene_id}`;
  document.title = `TAB: ${job.query}`;
  await follow(job.links);
  job = await getJSON(job.links.job);
  showResult(job);
  showAccounting(job);
  await Promise.all([showTrace(job), showArtifacts(job), showPictures(job),
    job.result ? drawScene($('scene3d'), job, url(`/v1/scenes/${job.scene_id}/preview.ply`)) : null]);
  document.body.dataset.ready = 'true';
}

main().catch((err) => {
  $('message').textContent = err instanceof KeyRequired ? 'this API needs an API key (enter it above)'
    : `cannot show this job: ${err.message}`;
  document.body.dataset.ready = err instanceof KeyRequired ? 'key' : 'error';
});
