import { test } from "node:test";
import assert from "node:assert/strict";
import { Selection } from "../../src/model/selection.js";
import { chartColor, inheritedMaterial, srgbToLinear } from "../../src/model/colors.js";

test("isolating hides every occurrence but the selected ones; show all brings them back", () => {
  const s = new Selection();
  let changes = 0;
  s.onChange(() => changes++);
  s.select([2, 3]);
  s.isolate([1, 2, 3, 4]);
  assert.deepEqual([...s.hidden].sort(), [1, 4]);
  s.showAll();
  assert.equal(s.hidden.size, 0);
  assert.equal(changes, 3);
  assert.equal(s.hover(2), true);
  assert.equal(s.hover(2), false, "hovering the same node again is no change");
});

test("an occurrence takes the nearest material above it", () => {
  const nodes = [
    { parent: -1, material: 4 },
    { parent: 0, material: -1 },
    { parent: 1, material: -1 },
    { parent: -1, material: -1 },
  ];
  assert.equal(inheritedMaterial(nodes, 2), 4);
  assert.equal(inheritedMaterial(nodes, 3), -1);
});

test("colours convert to linear and charts get distinct colours", () => {
  assert.equal(srgbToLinear(0), 0);
  assert.ok(Math.abs(srgbToLinear(1) - 1) < 1e-12);
  assert.ok(Math.abs(srgbToLinear(0.5) - 0.214) < 1e-3);
  const seen = new Set<string>();
  for (let id = 0; id < 64; id++)
    seen.add(
      chartColor(id)
        .map((c) => c.toFixed(3))
        .join(),
    );
  assert.equal(seen.size, 64);
});
