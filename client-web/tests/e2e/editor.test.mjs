// The browser editor as a person uses it: Chromium (Debian) driven by Playwright against a
// real cadmeshd, with the CLI as an independent second client and the Khronos validator
// checking the downloaded export. Screenshots of each state go to $CADMESH_SCREENSHOTS
// (default $CARGO_TARGET_DIR/web-screenshots); a blank 3D view fails the test that took it.
//
// The tests run in order and share one daemon and one browser: each step builds on the
// scene the previous ones opened, as a session in the editor does.

import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import { existsSync, readFileSync, writeFileSync } from "node:fs";
import { join } from "node:path";
import {
  Daemon,
  cli,
  launchBrowser,
  openEditor,
  probe,
  repo,
  shared,
  shot,
  tempDir,
  toasts,
  waitLoaded,
} from "./harness.mjs";

const bracket = join(repo, "fixtures/bracket_assembly.step");
const as1 = join(shared, "step/assemblies/as1-oc-214.stp");
const trj6 = join(shared, "step/assemblies/trj6_pm4-ec-203.stp");
const haveShared = existsSync(as1);

let cache;
let daemon;
let browser;
let context;
let page;

before(async () => {
  cache = tempDir("editor");
  daemon = new Daemon(join(cache.dir, "data"), ["--allow-dir", join(repo, "fixtures")]);
  await daemon.start();
  browser = await launchBrowser();
  context = await browser.newContext({
    viewport: { width: 1400, height: 900 },
    acceptDownloads: true,
  });
});

after(async () => {
  await browser?.close();
  await daemon?.stop();
  cache?.remove();
});

/** Uploads `file` through the page's file picker and waits for the scene to be drawn. */
async function upload(file) {
  const previous = (await probe(page)).scene;
  await page.click("#open");
  await page.setInputFiles("#file", file);
  return waitLoaded(page, { previous });
}

/** The part ids and triangle counts GetStats reports, read by the CLI. */
async function stats(sceneId) {
  const s = JSON.parse(await cli(daemon.url, ["stats", sceneId, "--json"]));
  return new Map(s.per_part.map((p) => [p.id, p]));
}

/** A leaf occurrence of `partId` that a click at its centre on screen would hit. */
async function clickablePoint(partId) {
  return page.evaluate((partId) => {
    const e = window.cadmesh;
    const p = e.probe();
    const scene = p.scene;
    // The centre of each occurrence's box first, then a triangle of each of its faces (the
    // centre of a nut is its hole).
    for (const faces of [false, true])
      for (let node = 0; node < p.nodes; node++) {
        const points = faces
          ? Array.from({ length: 64 }, (_, f) => e.screenPointOfFace(node, f))
          : [e.screenPointOf(node)];
        for (const at of points) {
          if (!at) continue;
          const hit = e.pickAt(at.x, at.y);
          if (hit && hit.node === node && (!partId || hit.partId === partId))
            return { node, ...at, scene };
        }
      }
    return null;
  }, partId ?? null);
}

async function submitTessellation({ chord, target, uv = true }) {
  await page.fill('#tessellation input[name="chordValue"]', String(chord));
  await page.selectOption('#tessellation select[name="target"]', target);
  await page.setChecked('#tessellation input[name="uv"]', uv);
  await page.click('#tessellation button[type="submit"]');
}

/** Waits until the page has a new revision of every part in `ids`, all drawn. */
async function waitRevisions(p, before, ids, timeout = 60_000) {
  await p.waitForFunction(
    ({ before, ids }) => {
      const now = window.cadmesh.probe();
      return (
        now.loaded === now.parts.length &&
        ids.every((id) => {
          const part = now.parts.find((x) => x.id === id);
          return part && part.revision !== before[id];
        })
      );
    },
    { before, ids },
    { timeout, polling: 50 },
  );
  return probe(p);
}

const revisions = (pr) => Object.fromEntries(pr.parts.map((p) => [p.id, p.revision]));

test("the daemon serves the editor on its own address", async () => {
  const index = await fetch(`${daemon.url}/`);
  assert.equal(index.status, 200);
  assert.match(await index.text(), /<title>cadmesh<\/title>/);
  assert.equal((await fetch(`${daemon.url}/no-such-file.js`)).status, 404);
  page = await openEditor(context, daemon.url);
  await shot(page, "01-empty", { drawn: false });
  assert.equal(await page.isVisible("#empty"), true);
  assert.deepEqual(page.errors, []);
});

test("a generated fixture uploads and shows its tree, colours and stats", async () => {
  const p = await upload(bracket);
  assert.equal(p.parts.length, 4, "4 prototypes (fixtures/README.md)");
  // The root's count is its leaves: 7 occurrences (fixtures/README.md).
  const rootCount = await page.textContent(".tree > ul > li > .item .count");
  assert.equal(rootCount, "7");
  assert.match(await page.textContent("#scene-name"), /bracket_assembly\.step · 4 parts/);
  assert.match(await page.textContent("#stats"), /occurrences\s*7/);
  await shot(page, "02-bracket");
});

test(
  "a real assembly (as1, OpenCascade 6.1) has the XCAF leaf count",
  { skip: !haveShared },
  async () => {
    const p = await upload(as1);
    // ../shared/fixtures/step/MANIFEST.md: 18 leaves, 5 protos.
    assert.equal(p.parts.length, 5);
    assert.equal(await page.textContent(".tree > ul > li > .item .count"), "18");
    const drawn = await page.evaluate(() => window.cadmesh.probe().drawCalls);
    assert.ok(
      drawn <= 5 * 2 + 2,
      `one instanced mesh per prototype and material: ${drawn} draw calls`,
    );
    // The page keeps the daemon's triangle order (face and chart per triangle line up with
    // the index): UV seams split vertices, so no vertex may be shared by two charts.
    const shared = await page.evaluate(() =>
      window.cadmesh.probe().parts.map((p) => {
        const m = window.cadmesh.meshOf(p.id);
        const chartOf = new Map();
        let n = 0;
        m.indices.forEach((v, k) => {
          const c = m.charts[Math.floor(k / 3)];
          if (chartOf.has(v) && chartOf.get(v) !== c) n++;
          chartOf.set(v, c);
        });
        return n;
      }),
    );
    assert.deepEqual(
      shared,
      shared.map(() => 0),
      "vertices shared across charts, per part",
    );
    await shot(page, "03-as1");

    // A part's CAD metadata shows beside its mesh figures.
    const leaf = await page.evaluate(() => {
      const row = [...document.querySelectorAll(".tree .item")].find(
        (r) => r.offsetParent !== null && r.querySelector(".count")?.textContent?.startsWith("×"),
      );
      return row ? Number(row.dataset.node) : null;
    });
    assert.ok(leaf !== null, "a part's row shows");
    await page.click(`.tree .item[data-node="${leaf}"]`);
    const inspector = await page.textContent("#inspector");
    assert.match(inspector, /From the CAD file/);
    assert.match(inspector, /product id/);
    assert.match(inspector, /validation volume\s*[0-9.]+/);
    await shot(page, "03b-as1-metadata");
  },
);

test("clicking a part in 3D selects its node in the tree, and the tree selects in 3D", async () => {
  const at = await clickablePoint();
  assert.ok(at, "some occurrence is visible");
  await page.mouse.click(at.x, at.y);
  let p = await probe(page);
  assert.deepEqual(p.selected, [at.node]);
  const marked = await page.$$eval(".tree .item.selected", (rows) =>
    rows.map((r) => Number(r.dataset.node)),
  );
  assert.deepEqual(marked, [at.node]);
  assert.match(await page.textContent("#inspector"), /triangles/);
  await shot(page, "04-selected-in-3d");

  // Another leaf, picked in the tree (one whose row shows: its parents are open).
  const other = await page.evaluate((skip) => {
    const rows = [...document.querySelectorAll(".tree .item")];
    const leaf = rows.find(
      (r) =>
        r.offsetParent !== null &&
        r.querySelector(".count")?.textContent?.startsWith("×") &&
        Number(r.dataset.node) !== skip,
    );
    return leaf ? Number(leaf.dataset.node) : null;
  }, at.node);
  await page.evaluate(
    (n) => document.querySelector(`.tree .item[data-node="${n}"]`).scrollIntoView(),
    other,
  );
  await page.click(`.tree .item[data-node="${other}"]`);
  p = await probe(page);
  assert.deepEqual(p.selected, [other]);
});

test("focus frames the selection; fit all frames the scene", async () => {
  const before = (await probe(page)).camera;
  await page.keyboard.press("f");
  const focused = (await probe(page)).camera;
  assert.notDeepEqual(focused, before);
  await shot(page, "05-focused");
  await page.keyboard.press("a");
  assert.notDeepEqual((await probe(page)).camera, focused);
});

test("display modes, normals, UV checker and chart colours toggle", async () => {
  const modes = async () => (await probe(page)).modes;
  await page.keyboard.press("w");
  assert.equal((await modes()).display, "edges");
  await shot(page, "06-edges");
  await page.keyboard.press("w");
  assert.equal((await modes()).display, "wire");
  await shot(page, "07-wireframe");
  await page.keyboard.press("w");
  assert.equal((await modes()).display, "shaded");
  await page.keyboard.press("n");
  assert.equal((await probe(page)).normals, true);
  await page.keyboard.press("f");
  await shot(page, "08-normals");
  await page.keyboard.press("n");
  assert.equal((await probe(page)).normals, false);
  await page.keyboard.press("a");
  await page.keyboard.press("u");
  assert.equal((await modes()).surface, "checker");
  await shot(page, "09-uv-checker");
  await page.keyboard.press("c");
  assert.equal((await modes()).surface, "charts");
  await shot(page, "10-chart-colours");
  await page.keyboard.press("c");
  assert.equal((await modes()).surface, "colors");
});

test("hide, isolate and show all", async () => {
  const sel = (await probe(page)).selected;
  await page.keyboard.press("h");
  assert.deepEqual((await probe(page)).hidden, sel);
  await page.keyboard.press("Alt+h");
  assert.deepEqual((await probe(page)).hidden, []);
  await page.keyboard.press("Shift+h");
  const p = await probe(page);
  assert.ok(p.hidden.length > 0 && !p.hidden.some((n) => sel.includes(n)));
  await shot(page, "11-isolated");
  await page.keyboard.press("Alt+h");
});

test("re-tessellating one part finer raises only its triangle count", async () => {
  const p = await probe(page);
  const part = p.selectedPart;
  assert.ok(part, "one part is selected");
  const before = await stats(p.scene);
  await submitTessellation({ chord: 0.0004, target: "part" });
  const after = await waitRevisions(page, revisions(p), [part]);
  const now = await stats(p.scene);
  for (const [id, s] of now) {
    if (id === part) assert.ok(s.triangles > before.get(id).triangles, `${id} finer`);
    else assert.equal(s.triangles, before.get(id).triangles, `${id} untouched`);
  }
  assert.equal(after.parts.find((x) => x.id === part).triangles, now.get(part).triangles);
  // Only the changed part was fetched again.
  assert.equal(after.metrics.fetched, p.metrics.fetched + 1);
  assert.match(
    await page.textContent("#inspector"),
    new RegExp(now.get(part).triangles.toLocaleString("en-US")),
  );
  await shot(page, "12-retessellated");
});

test("ctrl+z puts the part's parameters back", async () => {
  const p = await probe(page);
  const part = p.selectedPart;
  await page.keyboard.press("Control+z");
  await waitRevisions(page, revisions(p), [part]);
  const s = await stats(p.scene);
  assert.ok(s.get(part).triangles < p.parts.find((x) => x.id === part).triangles);
});

test("a triangle count meshes the selected part to it, and ctrl+z undoes it", async () => {
  const p = await probe(page);
  const part = p.selectedPart;
  const before = (await stats(p.scene)).get(part).triangles;
  await page.check('#tessellation input[name="chord"][value="triangles"]');
  await submitTessellation({ chord: 1500, target: "part" });
  await waitRevisions(page, revisions(p), [part]);
  const counted = (await stats(p.scene)).get(part).triangles;
  assert.ok(Math.abs(counted / 1500 - 1) <= 0.05, `${part}: ${counted} triangles for 1500`);
  await shot(page, "12b-triangle-count");
  await page.check('#tessellation input[name="chord"][value="relative"]');
  await page.fill('#tessellation input[name="chordValue"]', "0.002");
  // Hotkeys are the view's, not a text field's: leave the field first.
  await page.evaluate(() => document.activeElement.blur());
  const q = await probe(page);
  await page.keyboard.press("Control+z");
  await waitRevisions(page, revisions(q), [part]);
  assert.equal((await stats(p.scene)).get(part).triangles, before);
});

test("a largest edge re-meshes the selected part to it, and ctrl+z undoes it", async () => {
  const p = await probe(page);
  const part = p.selectedPart;
  const before = (await stats(p.scene)).get(part).triangles;
  await page.fill('#tessellation input[name="maxEdge"]', "4");
  await submitTessellation({ chord: 0.002, target: "part" });
  await waitRevisions(page, revisions(p), [part]);
  const bounded = (await stats(p.scene)).get(part).triangles;
  assert.ok(bounded > before, `${part}: ${before} -> ${bounded} triangles`);
  assert.match(await page.textContent("#inspector"), /max edge 4/);
  await shot(page, "12c-max-edge");
  await page.fill('#tessellation input[name="maxEdge"]', "0");
  await page.evaluate(() => document.activeElement.blur());
  const q = await probe(page);
  await page.keyboard.press("Control+z");
  await waitRevisions(page, revisions(q), [part]);
  assert.equal((await stats(p.scene)).get(part).triangles, before);
});

test("every part of the same type covers every instance", async () => {
  // The part with the most instances (bolts, nuts).
  const p0 = await probe(page);
  const scene = await page.evaluate(() => window.cadmesh.probe().parts);
  const stat = await stats(p0.scene);
  const many = [...stat.values()].sort((a, b) => b.instances - a.instances)[0];
  assert.ok(many.instances > 1);
  await page.keyboard.press("Escape");
  await page.keyboard.press("a");
  const at = await clickablePoint(many.id);
  assert.ok(at, `an occurrence of ${many.name} is visible`);
  await page.mouse.click(at.x, at.y);
  await submitTessellation({ chord: 0.001, target: "type" });
  const p = await waitRevisions(page, revisions(p0), [many.id]);
  const changed = p.parts.filter(
    (x) => x.revision !== p0.parts.find((y) => y.id === x.id).revision,
  );
  const now = await stats(p0.scene);
  const occurrences = changed.reduce((n, x) => n + now.get(x.id).instances, 0);
  assert.ok(occurrences >= many.instances, `${occurrences} occurrences re-meshed`);
  // Parts of another type kept their meshes.
  assert.ok(changed.length < scene.length);
  await shot(page, "13-same-type");
});

/** Chart pairs of `partId` that share a vertex position (adjacent across a B-rep edge). */
async function adjacentCharts(partId) {
  return page.evaluate((partId) => {
    const m = window.cadmesh.meshOf(partId);
    const at = new Map();
    const pairs = new Set();
    for (let t = 0; t < m.charts.length; t++) {
      for (let k = 0; k < 3; k++) {
        const v = m.indices[t * 3 + k];
        const key = `${m.positions[v * 3]},${m.positions[v * 3 + 1]},${m.positions[v * 3 + 2]}`;
        const c = m.charts[t];
        const seen = at.get(key) ?? new Set();
        for (const o of seen) if (o !== c) pairs.add(o < c ? `${o},${c}` : `${c},${o}`);
        seen.add(c);
        at.set(key, seen);
      }
    }
    return [...pairs].map((s) => s.split(",").map(Number));
  }, partId);
}

/** A click with Shift held (the mouse API takes no modifiers; the keyboard holds them). */
async function shiftClick({ x, y }) {
  await page.keyboard.down("Shift");
  await page.mouse.click(x, y);
  await page.keyboard.up("Shift");
}

/** Where to click chart `chart` of `partId`: one of its faces in 3D where one shows (in3d),
 *  else its place in the atlas; null when neither. */
async function pointOfChart(partId, chart) {
  return page.evaluate(
    ({ partId, chart }) => {
      const e = window.cadmesh;
      const m = e.meshOf(partId);
      const faces = new Set(m.faces.filter((_, t) => m.charts[t] === chart));
      for (const node of e.occurrencesOf(partId))
        for (const face of faces)
          for (let rank = 0; rank < 6; rank++) {
            const p = e.screenPointOfFace(node, face, rank);
            if (!p) continue;
            const hit = e.pickAt(p.x, p.y);
            if (hit && hit.partId === partId && hit.chart === chart) return { ...p, in3d: true };
          }
      return e.atlasPointOf(chart);
    },
    { partId, chart },
  );
}

/** Paints chart `chart`: a click on one of its faces in 3D where one shows, else in the atlas. */
async function paint(partId, chart) {
  const point = await pointOfChart(partId, chart);
  assert.ok(point, `chart ${chart} can be clicked`);
  if (point.in3d) await page.mouse.click(point.x, point.y);
  else await shiftClick(point);
  return point.in3d === true;
}

test("paint two adjacent charts and merge them; a merge that cannot flatten is refused", async () => {
  // The L-bracket of as1 (or the bracket's base plate without ../shared): plane faces.
  const p0 = await probe(page);
  const st = await stats(p0.scene);
  const part = [...st.values()].find((s) => /bracket|plate/i.test(s.name)) ?? [...st.values()][0];
  await page.keyboard.press("Escape");
  const at = await clickablePoint(part.id);
  assert.ok(at, `${part.name} is visible`);
  await page.mouse.click(at.x, at.y);
  await page.keyboard.press("f");
  await page.waitForFunction(() => window.cadmesh.probe().charts !== null);
  const charts = (await probe(page)).charts;
  const pairs = await adjacentCharts(part.id);
  assert.ok(pairs.length > 0, "the part has adjacent charts");
  // Pairs whose charts both show in the 3D view first: those are painted there.
  const shows = new Map();
  for (const c of new Set(pairs.flat()))
    shows.set(c, (await pointOfChart(part.id, c))?.in3d === true);
  pairs.sort(([a, b], [c, d]) => shows.get(c) + shows.get(d) - shows.get(a) - shows.get(b));
  await page.keyboard.press("p");
  let merged = false;
  let in3d = 0;
  for (const [a, b] of pairs.slice(0, 12)) {
    if (await paint(part.id, a)) in3d++;
    if (await paint(part.id, b)) in3d++;
    assert.deepEqual((await probe(page)).paint.sort(), [a, b].sort());
    await shot(page, "14-painted");
    const events = (await probe(page)).metrics.events.length;
    await page.click("#merge");
    // Merged (the paint is used up) or refused (the page says so); the echo of our own
    // change from WatchScene may come first and is neither.
    await page.waitForFunction((n) => {
      const p = window.cadmesh.probe();
      return p.paint.length === 0 || p.metrics.events.slice(n).some((e) => e.startsWith("refused"));
    }, events);
    const now = await probe(page);
    if (now.charts === charts - 1) {
      merged = true;
      break;
    }
    // A refused pair: the page says why, nothing changed, the paint stays for another try.
    assert.equal(now.charts, charts);
    assert.match(now.metrics.events.at(-1), /^refused: .*flatten/);
    assert.ok((await toasts(page)).some((t) => /merge refused/.test(t)));
    await paint(part.id, a);
    await paint(part.id, b);
  }
  assert.ok(merged, "some adjacent pair merges");
  assert.ok(in3d > 0, "at least one chart was painted in the 3D view");
  await shot(page, "15-merged");

  // Every chart at once cannot flatten (a closed solid): refused with the daemon's reason.
  const all = (await probe(page)).charts;
  const ids = await page.evaluate((id) => [...new Set(window.cadmesh.meshOf(id).charts)], part.id);
  for (const c of ids) await paint(part.id, c);
  assert.equal((await probe(page)).paint.length, ids.length);
  await page.click("#merge");
  await page.waitForFunction(() =>
    [...document.querySelectorAll("#toasts > *")].some((t) => /flatten/.test(t.textContent)),
  );
  assert.equal((await probe(page)).charts, all);
  await shot(page, "16-merge-refused");

  // Undo takes the merge back.
  await page.keyboard.press("Escape");
  await page.mouse.click(at.x, at.y);
  await page.waitForFunction(() => window.cadmesh.probe().charts !== null);
  await page.keyboard.press("Control+z");
  await page.waitForFunction((n) => window.cadmesh.probe().charts === n, charts);
});

test("the .glb download is valid glTF and what the CLI exports from the same cache", async () => {
  const p = await probe(page);
  const [download] = await Promise.all([page.waitForEvent("download"), page.click("#export-glb")]);
  const path = join(tempDir("glb").dir, download.suggestedFilename());
  await download.saveAs(path);
  const bytes = readFileSync(path);
  const validator = await import(join(process.env.CADMESH_GLTF_VALIDATOR ?? "", "index.js")).catch(
    () => null,
  );
  assert.ok(validator, "the Khronos glTF validator is installed (scripts/setup.sh)");
  const report = await validator.validateBytes(new Uint8Array(bytes));
  assert.equal(report.issues.numErrors, 0, JSON.stringify(report.issues.messages.slice(0, 5)));
  // The CLI converts the same file through the same daemon: the same cache entry, at the
  // parameters and charts this session gave it.
  const cliOut = join(tempDir("glb-cli").dir, "cli.glb");
  await cli(daemon.url, ["convert", haveShared ? as1 : bracket, "-o", cliOut]);
  assert.ok(bytes.equals(readFileSync(cliOut)), "the page downloads exactly what the CLI writes");
  assert.equal((await probe(page)).scene, p.scene);
});

test("with 3 LODs picked, the .glb holds MSFT_lod levels and equals the CLI's --lods 3", async () => {
  await page.selectOption("#export-lods", "3");
  await shot(page, "export-lods");
  const [download] = await Promise.all([page.waitForEvent("download"), page.click("#export-glb")]);
  const path = join(tempDir("glb-lods").dir, download.suggestedFilename());
  await download.saveAs(path);
  await page.selectOption("#export-lods", "1");
  const bytes = readFileSync(path);
  const validator = await import(join(process.env.CADMESH_GLTF_VALIDATOR ?? "", "index.js"));
  const report = await validator.validateBytes(new Uint8Array(bytes));
  assert.equal(report.issues.numErrors, 0, JSON.stringify(report.issues.messages.slice(0, 5)));
  const json = JSON.parse(bytes.subarray(20, 20 + bytes.readUInt32LE(12)).toString("utf8"));
  assert.deepEqual(json.extensionsUsed, ["MSFT_lod"]);
  const withLods = json.nodes.filter((n) => n.extensions?.MSFT_lod);
  assert.ok(withLods.length > 0, "no node has levels");
  for (const n of withLods) assert.equal(n.extensions.MSFT_lod.ids.length, 2);
  const cliOut = join(tempDir("glb-lods-cli").dir, "cli.glb");
  await cli(daemon.url, ["convert", haveShared ? as1 : bracket, "-o", cliOut, "--lods", "3"]);
  assert.ok(bytes.equals(readFileSync(cliOut)), "the page downloads exactly what the CLI writes");
});

test("with hidden parts dropped, the .glb equals the CLI's --remove-hidden parts", async () => {
  await page.selectOption("#export-hidden", "parts");
  await shot(page, "export-hidden");
  const [download] = await Promise.all([page.waitForEvent("download"), page.click("#export-glb")]);
  const path = join(tempDir("glb-hidden").dir, download.suggestedFilename());
  await download.saveAs(path);
  // The toast says what went (before it fades).
  await page.waitForFunction(() =>
    [...document.querySelectorAll("#toasts > *")].some((t) => /hidden part/.test(t.textContent)),
  );
  await page.selectOption("#export-hidden", "off");
  const bytes = readFileSync(path);
  const validator = await import(join(process.env.CADMESH_GLTF_VALIDATOR ?? "", "index.js"));
  const report = await validator.validateBytes(new Uint8Array(bytes));
  assert.equal(report.issues.numErrors, 0, JSON.stringify(report.issues.messages.slice(0, 5)));
  const cliOut = join(tempDir("glb-hidden-cli").dir, "cli.glb");
  await cli(daemon.url, [
    "convert",
    haveShared ? as1 : bracket,
    "-o",
    cliOut,
    "--remove-hidden",
    "parts",
  ]);
  assert.ok(bytes.equals(readFileSync(cliOut)), "the page downloads exactly what the CLI writes");
});

test("merged by material, the .glb draws each material once and equals the CLI's --merge", async () => {
  await page.selectOption("#export-merge", "by-material");
  await shot(page, "export-merge");
  const [download] = await Promise.all([page.waitForEvent("download"), page.click("#export-glb")]);
  const path = join(tempDir("glb-merge").dir, download.suggestedFilename());
  await download.saveAs(path);
  await page.waitForFunction(() =>
    [...document.querySelectorAll("#toasts > *")].some((t) => /Draw calls/.test(t.textContent)),
  );
  await page.selectOption("#export-merge", "off");
  const bytes = readFileSync(path);
  const validator = await import(join(process.env.CADMESH_GLTF_VALIDATOR ?? "", "index.js"));
  const report = await validator.validateBytes(new Uint8Array(bytes));
  assert.equal(report.issues.numErrors, 0, JSON.stringify(report.issues.messages.slice(0, 5)));
  const json = JSON.parse(bytes.subarray(20, 20 + bytes.readUInt32LE(12)).toString("utf8"));
  const drawn = json.nodes.filter((n) => n.mesh !== undefined);
  const primitives = drawn.map((n) => json.meshes[n.mesh].primitives.length);
  assert.equal(
    primitives.reduce((a, b) => a + b, 0),
    json.materials.length,
  );
  const cliOut = join(tempDir("glb-merge-cli").dir, "cli.glb");
  await cli(daemon.url, [
    "convert",
    haveShared ? as1 : bracket,
    "-o",
    cliOut,
    "--merge",
    "by-material",
  ]);
  assert.ok(bytes.equals(readFileSync(cliOut)), "the page downloads exactly what the CLI writes");
});

test("export choices saved as a profile download the same file, and the CLI uses it by name", async () => {
  await page.selectOption("#export-lods", "2");
  await page.selectOption("#export-merge", "by-material");
  await page.click("#export-save-profile");
  await page.fill("#profile-name", "game ready");
  await shot(page, "export-profile-dialog");
  await page.click("#profile-dialog button[value=save]");
  await page.waitForFunction(() =>
    [...document.querySelectorAll("#toasts > *")].some((t) =>
      /Saved export profile "game ready"/.test(t.textContent),
    ),
  );
  await page.waitForFunction(
    () => document.querySelector("#export-profile").value === "game ready",
  );
  // A chosen profile decides the three choices, shown but not editable.
  assert.ok(await page.isDisabled("#export-merge"));
  assert.equal(await page.inputValue("#export-merge"), "by-material");
  assert.equal(await page.inputValue("#export-lods"), "2");
  await shot(page, "export-profile-chosen");
  const [download] = await Promise.all([page.waitForEvent("download"), page.click("#export-glb")]);
  const path = join(tempDir("glb-profile").dir, download.suggestedFilename());
  await download.saveAs(path);
  const cliOut = join(tempDir("glb-profile-cli").dir, "cli.glb");
  await cli(daemon.url, [
    "convert",
    haveShared ? as1 : bracket,
    "-o",
    cliOut,
    "--profile",
    "game ready",
  ]);
  assert.ok(
    readFileSync(path).equals(readFileSync(cliOut)),
    "the page's download by profile is the CLI's --profile file",
  );
  // Back to the bar's own choices.
  await page.selectOption("#export-profile", "");
  assert.ok(!(await page.isDisabled("#export-merge")));
  await page.selectOption("#export-merge", "off");
  await page.selectOption("#export-lods", "1");
});

test("a second browser sees the first one's change without reloading", async () => {
  const p = await probe(page);
  const other = await browser.newContext({ viewport: { width: 1000, height: 700 } });
  const second = await openEditor(other, `${daemon.url}/?scene=${p.scene}`);
  await waitLoaded(second);
  const part = p.selectedPart ?? p.parts[0].id;
  const before = revisions(await probe(second));
  const asked = Date.now();
  await submitTessellation({ chord: 0.0008, target: "part" });
  const seen = await waitRevisions(second, before, [part], 20_000);
  console.log(
    `# the second browser drew the change ${Date.now() - asked} ms after it was asked for`,
  );
  assert.ok(seen.metrics.events.some((e) => e.startsWith("changed by web-")));
  await shot(second, "17-second-browser");
  // A link with &part= selects that part.
  const linked = await openEditor(other, `${daemon.url}/?scene=${p.scene}&part=${part}`);
  await waitLoaded(linked);
  assert.equal((await probe(linked)).selectedPart, part);
  await other.close();
});

test("a file that is not STEP gets a clear message and the cache keeps its scenes", async () => {
  const junk = join(tempDir("junk").dir, "notes.step");
  writeFileSync(junk, "this is not ISO 10303-21\n");
  const scenes = await cli(daemon.url, ["scenes"]);
  await page.click("#open");
  await page.setInputFiles("#file", junk);
  await page.waitForFunction(() =>
    [...document.querySelectorAll("#toasts > .error")].some((t) =>
      /notes\.step/.test(t.textContent),
    ),
  );
  const message = (await toasts(page)).find((t) => /notes\.step/.test(t));
  assert.match(message, /STEP|ISO-10303|not/i);
  await shot(page, "18-not-step");
  assert.equal(await cli(daemon.url, ["scenes"]), scenes);
});

test("an interrupted upload resumes where the daemon is", { skip: !existsSync(trj6) }, async () => {
  // The first try loses the connection after two chunks; the second sends only the rest.
  let puts = 0;
  await page.route("**/cadmesh.v1.Cadmesh/PutChunk", (route) => {
    puts++;
    return puts > 2 ? route.abort("connectionreset") : route.continue();
  });
  await page.click("#open");
  await page.setInputFiles("#file", trj6);
  await page.waitForFunction(() =>
    [...document.querySelectorAll("#toasts > .error")].some((t) => /trj6/.test(t.textContent)),
  );
  await page.waitForFunction(() =>
    [...document.querySelectorAll("#toasts > *")].some((t) =>
      /again to resume/.test(t.textContent),
    ),
  );
  await shot(page, "19-upload-interrupted", { drawn: false });
  await page.waitForFunction(() => window.cadmesh.probe().online, null, { timeout: 20_000 });
  await page.unroute("**/cadmesh.v1.Cadmesh/PutChunk");
  const offsets = [];
  page.on("request", (r) => {
    if (r.url().endsWith("/PutChunk")) offsets.push(r);
  });
  const previous = (await probe(page)).scene;
  await page.click("#open");
  await page.setInputFiles("#file", trj6);
  const p = await waitLoaded(page, { previous });
  const chunks = Math.ceil(readFileSync(trj6).length / (1 << 20));
  assert.equal(offsets.length, chunks - 2, `${chunks} chunks, 2 already there`);
  assert.equal(p.parts.length, 13, "MANIFEST: 13 protos");
});

test("the page recovers when the daemon is killed and restarted", async () => {
  const p = await probe(page);
  await daemon.stop("SIGKILL");
  await page.waitForFunction(() => !window.cadmesh.probe().online, null, { timeout: 20_000 });
  assert.match(await page.textContent("#banner"), /Cannot reach cadmeshd/);
  await shot(page, "20-daemon-down");
  await daemon.start();
  await page.waitForFunction(() => window.cadmesh.probe().online, null, { timeout: 30_000 });
  const back = await waitLoaded(page);
  assert.equal(back.scene, p.scene, "the scene is still in the cache");
  assert.equal(await page.isVisible("#banner"), false);
  await shot(page, "21-daemon-back");
});

test("a daemon with a token asks for it, refuses a wrong one and works with the right one", async () => {
  const dir = tempDir("token");
  const guarded = new Daemon(join(dir.dir, "data"), ["--token", "s3cret-token"]);
  await guarded.start();
  try {
    const tab = await openEditor(context, guarded.url);
    await tab.waitForSelector("#token-dialog[open]");
    await shot(tab, "22-token-asked", { drawn: false });
    await tab.fill("#token", "wrong");
    await tab.click('#token-dialog button[value="ok"]');
    await tab.waitForSelector("#token-dialog[open]");
    await tab.fill("#token", "s3cret-token");
    await tab.click('#token-dialog button[value="ok"]');
    await tab.click("#open");
    await tab.setInputFiles("#file", bracket);
    const p = await waitLoaded(tab);
    assert.equal(p.parts.length, 4);
    await shot(tab, "23-token-accepted");
    await tab.close();
  } finally {
    await guarded.stop();
    dir.remove();
  }
});

const plant = join(shared, "step/large/plant-215.step.gz");

test(
  "a large file's parts show while it is still read, then the whole scene opens",
  { skip: !existsSync(plant) },
  async () => {
    // 71 parts read part by part, for seconds: the page shows those read so far.
    await page.click("#open");
    await page.setInputFiles("#file", plant);
    await page.waitForFunction(
      () =>
        /importing: \d+ of 71 parts read/.test(document.querySelector("#scene-name").textContent) &&
        window.cadmesh.probe().loaded > 0,
      null,
      { timeout: 60_000, polling: 50 },
    );
    const early = await probe(page);
    assert.ok(early.loaded > 0 && early.parts.length <= 71, JSON.stringify(early.parts.length));
    await shot(page, "24-large-file-importing");
    await page.waitForFunction(
      () => {
        const p = window.cadmesh.probe();
        const name = document.querySelector("#scene-name").textContent;
        return !/importing/.test(name) && p.parts.length === 71 && p.loaded === 71;
      },
      null,
      { timeout: 120_000, polling: 100 },
    );
    const whole = await waitLoaded(page);
    // Every part shown early is in the whole scene under the same id.
    const ids = new Set(whole.parts.map((p) => p.id));
    assert.ok(early.parts.every((p) => ids.has(p.id)));
    assert.match(await page.textContent("#scene-name"), /plant-215.* · 71 parts/);
    // Framed whole, the plant's small parts are far apart (kilometres): the view holds
    // little colour, which the blank-view check would take for nothing drawn.
    await shot(page, "25-large-file-imported", { drawn: false });
  },
);
