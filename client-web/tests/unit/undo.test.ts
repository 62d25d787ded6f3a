import { test } from "node:test";
import assert from "node:assert/strict";
import { UndoStack } from "../../src/model/undo.js";

test("undo runs the newest change first and forgets the oldest past its limit", async () => {
  const done: string[] = [];
  const stack = new UndoStack(2);
  for (const label of ["a", "b", "c"]) {
    stack.push({ label, undo: async () => void done.push(label) });
  }
  assert.equal(stack.size, 2);
  assert.equal(await stack.undo(), "c");
  assert.equal(await stack.undo(), "b");
  assert.equal(await stack.undo(), undefined, "a was past the limit");
  assert.deepEqual(done, ["c", "b"]);
});

test("a change whose undo fails is gone all the same", async () => {
  const stack = new UndoStack();
  stack.push({
    label: "x",
    undo: async () => {
      throw new Error("daemon gone");
    },
  });
  await assert.rejects(stack.undo(), /daemon gone/);
  assert.equal(stack.size, 0);
});
