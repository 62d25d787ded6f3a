// Small DOM helpers: the page's elements by id, toasts, the banner and the progress box.

export function byId<T extends HTMLElement = HTMLElement>(id: string): T {
  const e = document.getElementById(id);
  if (!e) throw new Error(`the page has no #${id}`);
  return e as T;
}

export function el<K extends keyof HTMLElementTagNameMap>(
  tag: K,
  attrs: Record<string, string> = {},
  ...children: (Node | string)[]
): HTMLElementTagNameMap[K] {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") e.className = v;
    else e.setAttribute(k, v);
  }
  e.append(...children);
  return e;
}

/** A message in the corner for a few seconds (errors stay longer). */
export function toast(message: string, error = false): void {
  const t = el("div", { class: error ? "toast error" : "toast", role: "status" }, message);
  const box = byId("toasts");
  box.append(t);
  // A few at a time: a burst of edits must not wall off the view.
  while (box.children.length > 4) box.firstElementChild?.remove();
  setTimeout(() => t.remove(), error ? 9000 : 4000);
}

/** The banner over the view: a lasting condition (the daemon is down), or none. */
export function banner(message: string | null): void {
  const b = byId("banner");
  b.hidden = message === null;
  b.textContent = message ?? "";
}

/** The progress box: a label, a fraction, and a cancel button while work runs. */
export class ProgressBox {
  private readonly box = byId("progress");
  private cancel: (() => void) | null = null;

  constructor() {
    this.box.querySelector<HTMLButtonElement>(".cancel")!.onclick = () => this.cancel?.();
  }

  start(label: string, cancel: () => void): void {
    this.cancel = cancel;
    this.box.hidden = false;
    this.update(label, 0);
  }

  update(label: string, fraction: number): void {
    this.box.querySelector(".label")!.textContent = label;
    (this.box.querySelector(".fill") as HTMLElement).style.width = `${Math.round(fraction * 100)}%`;
  }

  done(): void {
    this.cancel = null;
    this.box.hidden = true;
  }

  /** Cancels the work shown, if any; whether there was some. */
  cancelRunning(): boolean {
    if (!this.cancel) return false;
    this.cancel();
    return true;
  }
}

export function formatBytes(n: number): string {
  if (n >= 1e9) return `${(n / 1e9).toFixed(2)} GB`;
  if (n >= 1e6) return `${(n / 1e6).toFixed(1)} MB`;
  if (n >= 1e3) return `${(n / 1e3).toFixed(0)} kB`;
  return `${n} B`;
}

export function kv(rows: [string, string][]): HTMLTableElement {
  return el(
    "table",
    { class: "kv" },
    ...rows.map(([k, v]) => el("tr", {}, el("td", {}, k), el("td", {}, v))),
  );
}
