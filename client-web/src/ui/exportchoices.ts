// What a download asks of the daemon beyond each part's LOD0: the bar's level, hidden-geometry
// and structure choices, or one of the scene's saved export profiles (which every client of
// the daemon — the CLI, farm jobs, another browser — can use by name). The profiles live in
// the daemon's cache; this only lists, saves and names them.

import type { MessageInitShape } from "@bufbuild/protobuf";
import {
  HiddenMode,
  MergeMode,
  type ExportOptions,
  type ExportProfile,
  type HiddenOptionsSchema,
  type StructureOptionsSchema,
} from "../gen/cadmesh/v1/cadmesh_pb.js";
import { byId, el } from "./dom.js";

/** The fields of an ExportRequest (or ExportOptions) the bar decides. */
export interface ExportChoice {
  profile?: string;
  lods?: number;
  hidden?: MessageInitShape<typeof HiddenOptionsSchema>;
  structure?: MessageInitShape<typeof StructureOptionsSchema>;
}

const HERE = "";

export class ExportChoices {
  private readonly profile = byId<HTMLSelectElement>("export-profile");
  private readonly lods = byId<HTMLSelectElement>("export-lods");
  private readonly hidden = byId<HTMLSelectElement>("export-hidden");
  private readonly merge = byId<HTMLSelectElement>("export-merge");
  private profiles: ExportProfile[] = [];

  constructor() {
    this.profile.onchange = () => this.showProfile();
  }

  /** The scene's profiles in the selector (keeping the one chosen when it still exists). */
  show(profiles: ExportProfile[], keep = this.profile.value): void {
    this.profiles = profiles;
    this.profile.replaceChildren(
      el("option", { value: HERE }, "Options here"),
      ...profiles.map((p) => el("option", { value: p.name }, `Profile: ${p.name}`)),
    );
    this.profile.value = profiles.some((p) => p.name === keep) ? keep : HERE;
    this.showProfile();
  }

  /** What the bar asks for: a profile by name, or the three choices. */
  choice(): ExportChoice {
    if (this.profile.value !== HERE) return { profile: this.profile.value };
    return this.options();
  }

  /** The three choices as export options (what "Save profile" saves). */
  options(): ExportChoice {
    const mode = { parts: HiddenMode.PARTS, faces: HiddenMode.FACES }[this.hidden.value];
    const merge = { "by-material": MergeMode.BY_MATERIAL, all: MergeMode.ALL }[this.merge.value];
    return {
      lods: Number(this.lods.value),
      hidden: mode === undefined ? undefined : { mode },
      structure:
        this.merge.value === "flatten"
          ? { flatten: true }
          : merge === undefined
            ? undefined
            : { merge },
    };
  }

  /** A chosen profile shows what it does in the three selectors, which it then decides. */
  private showProfile(): void {
    const chosen = this.profiles.find((p) => p.name === this.profile.value);
    for (const s of [this.lods, this.hidden, this.merge]) s.disabled = chosen !== undefined;
    if (chosen?.options) this.reflect(chosen.options);
  }

  private reflect(o: ExportOptions): void {
    const levels = o.lods > 1 ? o.lods : o.lodFactors.length + o.lodTriangles.length + 1;
    const lods = String(Math.min(levels, 4));
    this.lods.value = [...this.lods.options].some((x) => x.value === lods) ? lods : "1";
    this.hidden.value =
      o.hidden?.mode === HiddenMode.FACES
        ? "faces"
        : o.hidden?.mode === HiddenMode.PARTS
          ? "parts"
          : "off";
    const s = o.structure;
    this.merge.value =
      s?.merge === MergeMode.BY_MATERIAL
        ? "by-material"
        : s?.merge === MergeMode.ALL
          ? "all"
          : s?.flatten
            ? "flatten"
            : "off";
  }
}
