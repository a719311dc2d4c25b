// gpibot camera latency: flip the patch at the host's due times, report when each showed.
//
// The page's clock (performance.now) is put on the host's by round trips to
// /api/flash/clock: the host read its clock between our send and our receipt, so the
// offset from the sample of least round trip among the recent ones errs by less than half
// of that round trip. A change made in an animation frame is displayed with the next one,
// so a flip is made in the frame whose successor is nearest its due time, and the
// successor's time is reported as its paint.
"use strict";

const patch = document.getElementById("patch");
const status = document.getElementById("status");
const startButton = document.getElementById("start");
const samples = []; // {offset (s, host - page), rtt (s)}, the newest SYNC_KEEP
const SYNC_KEEP = 16;

function pageS() { return performance.now() / 1000; }

function best() {
  return samples.reduce((a, b) => (b.rtt < a.rtt ? b : a));
}

async function syncOnce() {
  const t0 = pageS();
  const r = await fetch("/api/flash/clock", { cache: "no-store" });
  const host = (await r.json()).t;
  const t1 = pageS();
  samples.push({ offset: host - (t0 + t1) / 2, rtt: t1 - t0 });
  if (samples.length > SYNC_KEEP) samples.shift();
}

async function post(path, body) {
  const r = await fetch(path, { method: "POST", body: JSON.stringify(body || {}),
                                headers: { "Content-Type": "application/json" } });
  if (!r.ok) throw new Error((await r.json()).error || r.statusText);
  return r.json();
}

function run(schedule) {
  const due = schedule.due, white = schedule.white;
  let next = 0, shown = null, last = null, frameS = 1 / 60;
  document.body.classList.add("running");
  function tick(ms) {
    const t = ms / 1000;
    if (last !== null) frameS = 0.9 * frameS + 0.1 * Math.min(t - last, 0.1);
    last = t;
    const s = best();
    if (shown !== null) { // displayed in this frame: report it on the host's clock
      const i = shown;
      shown = null;
      post("/api/flash/painted", { flip: i, t: t + s.offset, rtt: s.rtt })
        .catch((e) => { status.textContent = "the host refused a flip: " + e.message; });
      status.textContent = "flip " + (i + 1) + " of " + due.length;
      syncOnce().catch(() => {});
    }
    // Made now, shown at about t + frameS: flip if that is within half a frame of due.
    if (next < due.length && t + 1.5 * frameS >= due[next] - s.offset) {
      patch.classList.toggle("white", white[next]);
      patch.dataset.flip = String(next);
      patch.dataset.white = String(white[next]);
      shown = next;
      next += 1;
    }
    if (next < due.length || shown !== null) {
      requestAnimationFrame(tick);
    } else {
      status.textContent = "done: the result is in the terminal";
      document.body.classList.remove("running");
    }
  }
  requestAnimationFrame(tick);
}

async function start() {
  startButton.disabled = true;
  try {
    await document.documentElement.requestFullscreen();
  } catch (e) { /* not allowed here (a headless browser): the page as it is */ }
  try {
    for (let i = 0; i < 8; i++) await syncOnce();
    run(await post("/api/flash/start"));
  } catch (e) {
    status.textContent = "cannot reach gpibot: " + e.message;
    startButton.disabled = false;
  }
}

startButton.addEventListener("click", start);
syncOnce().then(() => {
  status.textContent = "ready; clock within " + (500 * best().rtt).toFixed(1) + " ms";
}).catch((e) => { status.textContent = "cannot reach gpibot: " + e.message; });
