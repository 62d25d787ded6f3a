// Builds the page into dist/ (what cadmeshd embeds): the TypeScript bundled by esbuild, the
// HTML and CSS copied, and dist/.stamp marking the build's time for the daemon's build check.
// With --tests, bundles the unit tests into dist-tests/ for node's test runner.
import { build } from "esbuild";
import { copyFileSync, mkdirSync, readdirSync, rmSync, writeFileSync } from "node:fs";

const tests = process.argv.includes("--tests");
if (tests) {
  rmSync("dist-tests", { recursive: true, force: true });
  const entryPoints = readdirSync("tests/unit")
    .filter((f) => f.endsWith(".test.ts"))
    .map((f) => `tests/unit/${f}`);
  await build({
    entryPoints,
    outdir: "dist-tests",
    bundle: true,
    platform: "node",
    format: "esm",
    outExtension: { ".js": ".mjs" },
    logLevel: "warning",
  });
} else {
  rmSync("dist", { recursive: true, force: true });
  mkdirSync("dist", { recursive: true });
  await build({
    entryPoints: ["src/main.ts"],
    outfile: "dist/app.js",
    bundle: true,
    format: "esm",
    target: "es2022",
    minify: true,
    sourcemap: false,
    legalComments: "none",
    logLevel: "warning",
  });
  copyFileSync("index.html", "dist/index.html");
  copyFileSync("style.css", "dist/style.css");
  copyFileSync("icon.svg", "dist/icon.svg");
  writeFileSync("dist/.stamp", `${new Date().toISOString()}\n`);
}
