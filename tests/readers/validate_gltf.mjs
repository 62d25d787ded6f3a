// Validates .glb files with the Khronos glTF validator; prints one JSON line per file:
// {"file", "errors", "warnings", "infos", "messages": [first errors]}. Exit 1 on any error.
// Usage: node validate_gltf.mjs VALIDATOR_DIR FILE...
import { readFileSync } from "node:fs";
import { createRequire } from "node:module";
import path from "node:path";

const [validatorDir, ...files] = process.argv.slice(2);
const require = createRequire(path.join(path.resolve(validatorDir), "index.js"));
const validator = require(path.resolve(validatorDir));
let failed = false;
for (const file of files) {
  const report = await validator.validateBytes(new Uint8Array(readFileSync(file)), {
    maxIssues: 50,
    format: "glb",
  });
  const issues = report.issues;
  const messages = issues.messages
    .filter((m) => m.severity === 0)
    .slice(0, 5)
    .map((m) => `${m.code} ${m.pointer ?? ""}: ${m.message}`);
  if (issues.numErrors > 0) failed = true;
  console.log(JSON.stringify({
    file,
    errors: issues.numErrors,
    warnings: issues.numWarnings,
    infos: issues.numInfos,
    messages,
    warning_codes: [...new Set(issues.messages.filter((m) => m.severity === 1).map((m) => m.code))],
  }));
}
process.exit(failed ? 1 : 0);
