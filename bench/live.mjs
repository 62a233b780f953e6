// Benchmark of `loomcap live`: latency from a sample leaving the virtual
// garment to the page's frame that shows it, and display frames per second,
// with the 9-node shirt and the full-body layout, the simulator at 100 Hz.
//
// Each display frame carries emit_ms, the wall-clock instant (ms since the
// epoch) at which the newest sample it holds was due at the garment; the page
// takes performance.timeOrigin + performance.now() at the requestAnimationFrame
// after the frame was drawn. Both clocks are this machine's.
//
// Also reported: the same difference when the frame's message reaches the page (the server's
// and the socket's share, before the page waits for an animation frame to draw it).
//
//   node bench/live.mjs [--seconds S] [--json]      (VENV selects the venv, default .venv)
import { launchBrowser, openPage, startLive } from '../web/tests/harness.mjs';

const args = process.argv.slice(2);
const seconds = Number(args[args.indexOf('--seconds') + 1] || 10);
const asJson = args.includes('--json');

function quantile(sorted, q) {
  if (!sorted.length) return NaN;
  const i = (sorted.length - 1) * q;
  const lo = Math.floor(i);
  const hi = Math.ceil(i);
  return sorted[lo] + (sorted[hi] - sorted[lo]) * (i - lo);
}

async function measure(browser, layout) {
  const server = await startLive(['--sim', '--layout', layout, '--rate', '100', '--fps', '60']);
  try {
    const { page, errors } = await openPage(browser, server.url);
    await page.waitForFunction(() => window.__live && window.__live.framesDrawn > 20, null, { timeout: 20000 });
    await page.waitForTimeout(1000); // settle
    const start = await page.evaluate(() => ({
      drawn: window.__live.framesDrawn, received: window.__live.framesReceived,
      latencies: window.__live.latencies.length, arrivals: window.__live.arrivals.length, t: performance.now(),
      frames: window.__live.frame.link.frames,
    }));
    await page.waitForTimeout(seconds * 1000);
    const end = await page.evaluate((from) => ({
      drawn: window.__live.framesDrawn, received: window.__live.framesReceived,
      latencies: window.__live.latencies.slice(from.latencies), arrivals: window.__live.arrivals.slice(from.arrivals),
      t: performance.now(),
      frames: window.__live.frame.link.frames, nodes: window.__live.hello.nodes.length,
      rate: window.__live.hello.rate_hz,
    }), start);
    const wall = (end.t - start.t) / 1000;
    const sorted = [...end.latencies].sort((a, b) => a - b);
    const arrived = [...end.arrivals].sort((a, b) => a - b);
    await page.close();
    return {
      layout, nodes: end.nodes, sync_rate_hz: end.rate, seconds: Number(wall.toFixed(2)),
      display_fps: Number(((end.drawn - start.drawn) / wall).toFixed(1)),
      frames_received_per_s: Number(((end.received - start.received) / wall).toFixed(1)),
      offbody_frames_per_s: Number(((end.frames - start.frames) / wall).toFixed(1)),
      latency_ms: {
        samples: sorted.length, median: Number(quantile(sorted, 0.5).toFixed(1)),
        p95: Number(quantile(sorted, 0.95).toFixed(1)), max: Number(sorted[sorted.length - 1].toFixed(1)),
      },
      // the same stamp when the frame's message reaches the page, before it waits to be drawn
      arrival_latency_ms: { median: Number(quantile(arrived, 0.5).toFixed(1)), p95: Number(quantile(arrived, 0.95).toFixed(1)) },
      console_errors: errors.length,
    };
  } finally {
    await server.stop();
  }
}

const browser = await launchBrowser();
const results = [];
try {
  for (const layout of ['upper_body', 'full_body']) results.push(await measure(browser, layout));
} finally {
  await browser.close();
}
if (asJson) {
  console.log(JSON.stringify(results, null, 1));
} else {
  console.log('loomcap live: sample-to-display latency and display rate (simulator at 100 Hz, page asks 60 fps)');
  for (const r of results) {
    console.log(`  ${r.layout.padEnd(10)} ${String(r.nodes).padStart(2)} nodes: ${r.display_fps} fps drawn, `
      + `${r.frames_received_per_s} frames/s received, ${r.offbody_frames_per_s} off-body frames/s; latency `
      + `median ${r.latency_ms.median} ms, p95 ${r.latency_ms.p95} ms, max ${r.latency_ms.max} ms `
      + `(${r.latency_ms.samples} frames, ${r.seconds} s); at the page's socket median ${r.arrival_latency_ms.median} ms, `
      + `p95 ${r.arrival_latency_ms.p95} ms`);
  }
}
