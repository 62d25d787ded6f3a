// Undo of the user's last changes (parameters, chart edits): each change records how to put
// back what it replaced; Ctrl+Z runs the newest.

export interface Change {
  label: string;
  undo: () => Promise<void>;
}

export class UndoStack {
  private changes: Change[] = [];
  constructor(private readonly limit = 50) {}

  push(change: Change): void {
    this.changes.push(change);
    if (this.changes.length > this.limit) this.changes.shift();
  }

  get size(): number {
    return this.changes.length;
  }

  peek(): Change | undefined {
    return this.changes[this.changes.length - 1];
  }

  /** Undoes the newest change; it stays undone even if undoing fails part way. */
  async undo(): Promise<string | undefined> {
    const change = this.changes.pop();
    if (!change) return undefined;
    await change.undo();
    return change.label;
  }
}
