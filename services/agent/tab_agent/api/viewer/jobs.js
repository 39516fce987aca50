// The jobs page: the newest 100 jobs, refreshed every 2 s while any is active.
import { KeyRequired, el, getJSON } from './api.js';

const body = document.querySelector('#jobs tbody');

function row(job) {
  const bar = el('div', { class: 'bar' }, el('div'));
  bar.firstChild.style.width = `${Math.round(job.progress * 100)}%`;
  return el('tr', { 'data-job': job.job_id },
    el('td', {}, el('a', { href: `jobs/${job.job_id}` }, job.job_id.slice(0, 12))),
    el('td', {}, job.scene_id), el('td', {}, job.query),
    el('td', {}, el('span', { class: `status ${job.status}` }, job.status)),
    el('td', {}, job.stage ?? ''), el('td', {}, bar),
    el('td', {}, new Date(job.created_at).toLocaleString()));
}

async function refresh() {
  const page = await getJSON('/v1/jobs?limit=100');
  body.replaceChildren(...page.data.map(row));
  document.getElementById('empty').hidden = page.count > 0;
  document.getElementById('updated').textContent = `updated ${new Date().toLocaleTimeString()}`;
  const active = page.data.some((j) => j.status === 'queued' || j.status === 'running');
  setTimeout(refresh, active ? 2000 : 10000);
}

refresh().catch((err) => {
  document.getElementById('updated').textContent = err instanceof KeyRequired ? 'this API needs an API key'
    : `cannot list jobs: ${err.message}`;
});
