// The assembly tree as the page shows it, built from the scene's flat node list (parents
// first, as cadmesh.v1.Scene sends it).

export interface FlatNode {
  name: string;
  parent: number;
  partId: string;
}

export interface TreeNode {
  index: number;
  name: string;
  partId: string;
  children: TreeNode[];
  /** Occurrences (leaves) under this node, itself included for a leaf. */
  leaves: number;
}

/** The roots of the tree of `nodes`; a parent index out of order is treated as a root. */
export function buildTree(nodes: readonly FlatNode[]): TreeNode[] {
  const made: TreeNode[] = nodes.map((n, index) => ({
    index,
    name: n.name,
    partId: n.partId,
    children: [],
    leaves: 0,
  }));
  const roots: TreeNode[] = [];
  nodes.forEach((n, i) => {
    if (n.parent >= 0 && n.parent < i) made[n.parent].children.push(made[i]);
    else roots.push(made[i]);
  });
  const count = (t: TreeNode): number => {
    t.leaves = t.children.length === 0 ? (t.partId ? 1 : 0) : 0;
    for (const c of t.children) t.leaves += count(c);
    return t.leaves;
  };
  roots.forEach(count);
  return roots;
}

/** Every node index under `node` (itself included), depth first. */
export function subtree(node: TreeNode): number[] {
  const out: number[] = [];
  const walk = (t: TreeNode) => {
    out.push(t.index);
    t.children.forEach(walk);
  };
  walk(node);
  return out;
}

/** Indices of the nodes from the root down to `index` (for expanding the tree to it). */
export function pathTo(nodes: readonly FlatNode[], index: number): number[] {
  const path: number[] = [];
  let at = index;
  const seen = new Set<number>();
  while (at >= 0 && at < nodes.length && !seen.has(at)) {
    seen.add(at);
    path.unshift(at);
    at = nodes[at].parent;
  }
  return path;
}
