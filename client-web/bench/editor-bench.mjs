// Editor benchmark (not a test; scripts/bench-web.sh runs it): for each STEP file, a release
// cadmeshd with its cache warm (the CLI imported and exported the scene through it), then the
// page opened on the scene in a fresh browser profile. Prints: page load to the whole assembly
// drawn (cold browser cache, then warm), draw calls per frame against GPU meshes and
// prototypes, bytes the browser received against the .glb of the same scene, one-part update
// from "apply" to the new mesh drawn, and orbit frame times (software WebGL here: SwiftShader,
// no GPU, so a desktop browser is much faster).

import { statSync } from "node:fs";
import { join } from "node:path";
import {
  Daemon,
  cli,
  launchBrowser,
  openEditor,
  probe,
  tempDir,
  waitLoaded,
} from "../tests/e2e/harness.mjs";

const files = process.argv.slice(2);
if (!files.length) {
  console.error("usage: node bench/editor-bench.mjs STEP...");
  process.exit(2);
}

const median = (xs) => [...xs].sort((a, b) => a - b)[Math.floor(xs.length / 2)];
const p95 = (xs) =>
  [...xs].sort((a, b) => a - b)[Math.min(xs.length - 1, Math.floor(xs.length * 0.95))];

/** Bytes of every response the page receives (gRPC-web bodies, the page's own files). */
function countBytes(page) {
  const counter = { bytes: 0 };
  page.on("requestfinished", async (r) => {
    const sizes = await r.sizes().catch(() => null);
    if (sizes) counter.bytes += sizes.responseBodySize + sizes.responseHeadersSize;
  });
  return counter;
}

async function benchOne(browser, file) {
  const cache = tempDir("bench");
  const daemon = new Daemon(join(cache.dir, "data"), ["--allow-dir", "/"]);
  await daemon.start();
  try {
    const imported = JSON.parse(await cli(daemon.url, ["import", file, "--json"]));
    const sceneId = imported.scene_id;
    const glb = join(cache.dir, "scene.glb");
    // Meshes every part (UVs on, the defaults) into the daemon's cache, and gives the size
    // of the same scene as one .glb.
    await cli(daemon.url, ["convert", file, "-o", glb]);
    const glbBytes = statSync(glb).size;

    const rows = {};
    for (const run of ["cold", "warm"]) {
      const context =
        run === "cold"
          ? await browser.newContext({ viewport: { width: 1400, height: 900 } })
          : rows.context;
      const page = await openEditor(context, `${daemon.url}/?scene=${sceneId}`);
      const counter = countBytes(page);
      const p = await waitLoaded(page, { timeout: 600_000 });
      const m = p.metrics;
      rows[run] = {
        drawnMs: m.allDrawn,
        fetched: m.fetched,
        fromBrowserCache: m.fromBrowserCache,
        meshBytes: m.meshBytes,
        received: counter.bytes,
      };
      rows.context = context;
      rows.page = page;
      rows.probe = p;
    }
    const page = rows.page;
    const p = rows.probe;

    // One-part updates: a visible part, finer and coarser in turn, from apply to drawn.
    const updates = [];
    // The centre of an occurrence's box, else a triangle of one of its faces (the centre of a
    // pipe is its bore).
    const at = await page.evaluate(() => {
      const e = window.cadmesh;
      const nodes = e.probe().nodes;
      for (const faces of [false, true])
        for (let node = 0; node < nodes; node++) {
          const points = faces
            ? Array.from({ length: 16 }, (_, f) => e.screenPointOfFace(node, f))
            : [e.screenPointOf(node)];
          for (const pt of points) {
            const hit = pt && e.pickAt(pt.x, pt.y);
            if (hit && hit.node === node) return pt;
          }
        }
      return null;
    });
    if (at) {
      await page.mouse.click(at.x, at.y);
      for (let i = 0; i < 8; i++) {
        const chord = [0.0015, 0.0025][i % 2] + i * 1e-5;
        await page.fill('#tessellation input[name="chordValue"]', String(chord));
        await page.selectOption('#tessellation select[name="target"]', "part");
        await page.click('#tessellation button[type="submit"]');
        await page.waitForFunction(
          () => window.cadmesh.probe().metrics.lastUpdate?.drawn > 0,
          null,
          {
            timeout: 120_000,
          },
        );
        const u = (await probe(page)).metrics.lastUpdate;
        updates.push(u.drawn - u.asked);
      }
    }

    const frames = await page.evaluate(() => window.cadmesh.orbitFrameTimes(60));
    const drawCalls = await page.evaluate(() => window.cadmesh.probe().drawCalls);
    const name = file.split("/").pop();
    const mb = (b) => `${(b / 1e6).toFixed(1)} MB`;
    console.log(
      `\n${name}: ${p.parts.length} prototypes, ${p.gpuMeshes} GPU meshes (prototype × colour), .glb ${mb(glbBytes)}`,
    );
    for (const run of ["cold", "warm"]) {
      const r = rows[run];
      console.log(
        `  page load -> all drawn, ${run} browser cache: ${(r.drawnMs / 1000).toFixed(2)} s ` +
          `(${r.fetched} meshes fetched, ${r.fromBrowserCache} from the browser's cache; received ${mb(r.received)}, ` +
          `mesh payloads ${mb(r.meshBytes)} = ${((r.meshBytes / glbBytes) * 100).toFixed(0)} % of the .glb)`,
      );
    }
    console.log(
      `  draw calls per frame: ${drawCalls} (GPU meshes ${p.gpuMeshes}, prototypes ${p.parts.length})`,
    );
    if (updates.length)
      console.log(
        `  one-part update, apply -> drawn: median ${median(updates).toFixed(0)} ms, max ${Math.max(...updates).toFixed(0)} ms (${updates.length} edits)`,
      );
    else {
      const why = await page.evaluate(() => {
        const e = window.cadmesh;
        const p = e.probe();
        let onscreen = 0;
        let hits = 0;
        for (let n = 0; n < p.nodes; n++) {
          const pt = e.screenPointOf(n);
          if (pt) onscreen++;
          if (pt && e.pickAt(pt.x, pt.y)) hits++;
        }
        return { nodes: p.nodes, ready: p.ready, onscreen, hits, camera: p.camera };
      });
      console.log(`  one-part update: no part visible to click (${JSON.stringify(why)})`);
    }
    console.log(
      `  orbit, 1400x900, SwiftShader (CPU): median ${median(frames).toFixed(1)} ms/frame, p95 ${p95(frames).toFixed(1)} ms (${(1000 / median(frames)).toFixed(0)} fps)`,
    );
    await rows.context.close();
  } finally {
    await daemon.stop();
    cache.remove();
  }
}

const browser = await launchBrowser();
try {
  for (const f of files) await benchOne(browser, f);
} finally {
  await browser.close();
}
