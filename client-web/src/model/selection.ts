// Which occurrences are selected, hidden and hovered: plain state the viewer and the panels
// read, changed only through these methods.

export class Selection {
  selected = new Set<number>();
  hidden = new Set<number>();
  hovered: number | null = null;
  private listeners: (() => void)[] = [];

  onChange(f: () => void): void {
    this.listeners.push(f);
  }

  private changed(): void {
    this.listeners.forEach((f) => f());
  }

  /** Selects exactly `nodes` (or adds them with `add`). */
  select(nodes: Iterable<number>, add = false): void {
    if (!add) this.selected.clear();
    for (const n of nodes) this.selected.add(n);
    this.changed();
  }

  clear(): void {
    if (this.selected.size === 0) return;
    this.selected.clear();
    this.changed();
  }

  hover(node: number | null): boolean {
    if (this.hovered === node) return false;
    this.hovered = node;
    return true;
  }

  /** Hides the selection. */
  hideSelected(): void {
    for (const n of this.selected) this.hidden.add(n);
    this.changed();
  }

  /** Hides everything but the selection (of `all` occurrences). */
  isolate(all: Iterable<number>): void {
    this.hidden.clear();
    for (const n of all) if (!this.selected.has(n)) this.hidden.add(n);
    this.changed();
  }

  showAll(): void {
    this.hidden.clear();
    this.changed();
  }
}
