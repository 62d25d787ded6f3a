import { test } from "node:test";
import assert from "node:assert/strict";
import { buildTree, pathTo, subtree } from "../../src/model/tree.js";

const nodes = [
  { name: "rig", parent: -1, partId: "" },
  { name: "arm", parent: 0, partId: "" },
  { name: "bolt:1", parent: 1, partId: "p-bolt" },
  { name: "bolt:2", parent: 1, partId: "p-bolt" },
  { name: "base", parent: 0, partId: "p-base" },
  { name: "empty group", parent: 0, partId: "" },
];

test("the tree counts the occurrences under each node", () => {
  const [root] = buildTree(nodes);
  assert.equal(root.leaves, 3);
  assert.equal(root.children[0].leaves, 2);
  assert.equal(root.children[2].leaves, 0, "an empty assembly has no occurrences");
  assert.deepEqual(subtree(root.children[0]), [1, 2, 3]);
});

test("a parent listed after its child makes the child a root instead of a cycle", () => {
  const roots = buildTree([
    { name: "a", parent: 1, partId: "x" },
    { name: "b", parent: -1, partId: "" },
  ]);
  assert.equal(roots.length, 2);
});

test("the path to a node runs from its root down", () => {
  assert.deepEqual(pathTo(nodes, 3), [0, 1, 3]);
  const looped = [
    { name: "a", parent: 1, partId: "" },
    { name: "b", parent: 0, partId: "" },
  ];
  assert.deepEqual(pathTo(looped, 0), [1, 0], "a loop ends the walk");
});
