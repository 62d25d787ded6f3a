// The assembly tree: names as in the CAD file, instance counts, expand and collapse; a click
// selects the node's occurrences, and a selection made in 3D shows here.

import { buildTree, pathTo, subtree, type FlatNode, type TreeNode } from "../model/tree.js";
import { el } from "./dom.js";

export class TreePanel {
  private roots: TreeNode[] = [];
  private items = new Map<number, HTMLElement>();
  private expanded = new Set<number>();
  private nodes: FlatNode[] = [];
  /** Called with the occurrences a click selects (all under an assembly), and the node. */
  onSelect: (nodes: number[], node: number, add: boolean) => void = () => {};

  constructor(private readonly root: HTMLElement) {}

  show(nodes: FlatNode[], instances: Map<string, number>): void {
    this.nodes = nodes;
    this.roots = buildTree(nodes);
    this.items.clear();
    this.expanded = new Set(this.roots.map((r) => r.index));
    this.root.replaceChildren(this.list(this.roots, instances));
  }

  private list(nodes: TreeNode[], instances: Map<string, number>): HTMLUListElement {
    return el("ul", {}, ...nodes.map((n) => this.item(n, instances)));
  }

  private item(n: TreeNode, instances: Map<string, number>): HTMLLIElement {
    const open = this.expanded.has(n.index);
    const toggle = el("span", { class: "toggle" }, n.children.length ? (open ? "▾" : "▸") : "");
    const count = n.partId ? `×${instances.get(n.partId) ?? 1}` : n.leaves > 0 ? `${n.leaves}` : "";
    const row = el(
      "div",
      { class: "item", "data-node": String(n.index), title: n.name },
      toggle,
      el("span", { class: "name" }, n.name || (n.partId ? "part" : "assembly")),
      el("span", { class: "count" }, count),
    );
    this.items.set(n.index, row);
    const li = el("li", {}, row);
    const kids = n.children.length ? this.list(n.children, instances) : null;
    if (kids) {
      kids.hidden = !open;
      li.append(kids);
    }
    toggle.onclick = (e) => {
      e.stopPropagation();
      if (!kids) return;
      kids.hidden = !kids.hidden;
      toggle.textContent = kids.hidden ? "▸" : "▾";
    };
    row.onclick = (e) => {
      const under = subtree(n).filter((i) => this.nodes[i].partId);
      this.onSelect(under, n.index, e.shiftKey || e.ctrlKey || e.metaKey);
    };
    return li;
  }

  /** Marks `selected` and `hidden`; expands to and reveals `reveal`. */
  mark(selected: Set<number>, hidden: Set<number>, reveal?: number): void {
    for (const [i, row] of this.items) {
      row.classList.toggle("selected", selected.has(i));
      row.classList.toggle("hidden-node", hidden.has(i));
    }
    if (reveal === undefined) return;
    for (const i of pathTo(this.nodes, reveal)) {
      const row = this.items.get(i);
      const kids = row?.parentElement?.querySelector(":scope > ul") as HTMLElement | null;
      if (kids && i !== reveal) {
        kids.hidden = false;
        const t = row?.querySelector(".toggle");
        if (t) t.textContent = "▾";
      }
    }
    this.items.get(reveal)?.scrollIntoView({ block: "nearest" });
  }
}
