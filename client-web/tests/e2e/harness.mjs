// What the end-to-end tests run against: a real cadmeshd on a loopback port (its own cache in
// a temporary directory), Chromium from Debian driven by Playwright, the CLI as a second,
// independent client, and screenshots that must show a drawn scene.

import { spawn, execFile } from "node:child_process";
import { mkdirSync, mkdtempSync, createWriteStream, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { join, resolve } from "node:path";
import { promisify } from "node:util";
import { chromium } from "playwright-core";

const here = new URL(".", import.meta.url).pathname;
export const repo = resolve(here, "../../..");
const target =
  process.env.CARGO_TARGET_DIR ?? join(process.env.HOME ?? "/tmp", ".cache/cadmesh/target");
const profile = process.env.CADMESH_PROFILE ?? "debug";
export const bin = {
  daemon: process.env.CADMESHD ?? join(target, profile, "cadmeshd"),
  cli: process.env.CADMESH_CLI ?? join(target, profile, "cadmesh"),
};
export const shared = process.env.CADMESH_SHARED ?? resolve(repo, "../shared/fixtures");
export const screenshots = process.env.CADMESH_SCREENSHOTS ?? join(target, "web-screenshots");
const chromiumPath = process.env.CHROMIUM ?? "/usr/bin/chromium";

/** A cadmeshd child process. */
export class Daemon {
  constructor(dataDir, args = []) {
    this.dataDir = dataDir;
    this.args = args;
    this.port = 0;
    this.child = null;
    this.log = join(dataDir, "..", `cadmeshd-${Date.now()}.log`);
  }

  /** Starts it (on the port it had before, when restarted) and waits for its address. */
  async start() {
    const args = ["--listen", `127.0.0.1:${this.port}`, "--data-dir", this.dataDir, ...this.args];
    const child = spawn(bin.daemon, args, { stdio: ["ignore", "pipe", "pipe"] });
    this.child = child;
    const log = createWriteStream(this.log, { flags: "a" });
    child.stderr.pipe(log);
    this.exited = new Promise((ok) => child.once("exit", ok));
    this.url = await new Promise((ok, fail) => {
      let out = "";
      const timer = setTimeout(
        () => fail(new Error(`cadmeshd did not start: see ${this.log}`)),
        60_000,
      );
      child.stdout.on("data", (d) => {
        out += d;
        const m = /cadmeshd listening on ([\d.]+):(\d+)/.exec(out);
        if (m) {
          clearTimeout(timer);
          this.port = Number(m[2]);
          ok(`http://127.0.0.1:${this.port}`);
        }
      });
      child.once("exit", (code) => fail(new Error(`cadmeshd exited (${code}): see ${this.log}`)));
    });
    return this.url;
  }

  /** Stops it: gracefully, or with SIGKILL as a crash would. */
  async stop(signal = "SIGTERM") {
    if (!this.child || this.child.exitCode !== null) return;
    this.child.kill(signal);
    await this.exited;
  }
}

/** A fresh directory for one daemon's cache. */
export function tempDir(name) {
  const dir = mkdtempSync(join(tmpdir(), `cadmesh-e2e-${name}-`));
  return { dir, remove: () => rmSync(dir, { recursive: true, force: true }) };
}

/** Runs the CLI against `server` and parses its JSON output. */
export async function cli(server, args, token) {
  const env = { ...process.env, CADMESH_SERVER: server };
  if (token) env.CADMESH_TOKEN = token;
  const { stdout } = await promisify(execFile)(bin.cli, args, { env, maxBuffer: 64 << 20 });
  return stdout;
}

export async function launchBrowser() {
  return chromium.launch({
    executablePath: chromiumPath,
    // Software WebGL (SwiftShader): the test machine has no GPU.
    args: [
      "--no-sandbox",
      "--use-gl=angle",
      "--use-angle=swiftshader",
      "--enable-unsafe-swiftshader",
      "--ignore-gpu-blocklist",
    ],
  });
}

/** A page of the editor at `url`, recording page errors and failed calls for the assertions. */
export async function openEditor(context, url) {
  const page = await context.newPage();
  page.errors = [];
  page.on("pageerror", (e) => page.errors.push(e.message));
  await page.goto(url);
  await page.waitForFunction(() => window.cadmesh !== undefined);
  return page;
}

export const probe = (page) => page.evaluate(() => window.cadmesh.probe());

/** Waits until the page shows a scene (other than `previous`, when given) with every part's
 *  mesh. */
export async function waitLoaded(page, { previous = null, timeout = 120_000 } = {}) {
  await waitOrExplain(page, "the scene never finished loading", () =>
    page.waitForFunction(
      (previous) => {
        const p = window.cadmesh.probe();
        return p.ready && p.scene !== previous && p.parts.length > 0 && p.loaded === p.parts.length;
      },
      previous,
      { timeout, polling: 100 },
    ),
  );
  return probe(page);
}

/** Runs `wait`; when it fails, a screenshot, the toasts and the page's state explain why. */
export async function waitOrExplain(page, what, wait) {
  try {
    return await wait();
  } catch (e) {
    mkdirSync(screenshots, { recursive: true });
    const file = join(screenshots, `failed-${Date.now()}.png`);
    await page.screenshot({ path: file }).catch(() => {});
    const state = await probe(page).catch(() => null);
    const said = await toasts(page).catch(() => []);
    throw new Error(
      `${what}: ${e.message}\n  toasts: ${JSON.stringify(said)}\n  state: ${JSON.stringify({
        scene: state?.scene,
        parts: state?.parts?.length,
        loaded: state?.loaded,
        online: state?.online,
        events: state?.metrics?.events?.slice(-5),
      })}\n  screenshot: ${file}`,
    );
  }
}

/** Saves a screenshot under `name`; with `drawn`, fails unless the 3D view shows a model. */
export async function shot(page, name, { drawn = true } = {}) {
  mkdirSync(screenshots, { recursive: true });
  await page.evaluate(() => new Promise((ok) => requestAnimationFrame(() => ok())));
  await page.screenshot({ path: join(screenshots, `${name}.png`) });
  if (!drawn) return;
  const px = await page.evaluate(() => window.cadmesh.pixelStats());
  if (px.distinct < 3 || px.covered < 0.002) {
    throw new Error(
      `screenshot ${name}: the 3D view looks blank (${px.distinct} colours, ${(px.covered * 100).toFixed(1)} % covered)`,
    );
  }
}

/** Toasts the page is showing now. */
export const toasts = (page) =>
  page.$$eval("#toasts > *", (ts) => ts.map((t) => t.textContent ?? ""));
