// The trait sliders of `faceskin view MODEL --db DB` (faceskin.viewer.traits): one per trait of the database,
// w in [-1, 1] with sum |w| <= 1 (as `faceskin edit --trait`; a slider stops where the others leave no room).
// Moving one blends the surface BRDF in the shader (SkinRenderer.setTraitWeights, edit_coefficients);
// releasing it asks the server for the albedo edited by the same weights (/edit/albedo?TRAIT=W&...) and
// uploads it (SkinRenderer.setAlbedo): the editor's histogram matching runs in Python, not in the page.
import { SkinRenderer } from "./skin";

const STEP = 0.05;

export interface TraitControls {
  weights: () => Record<string, number>;
  /** Set the sliders (clamped as by hand), blend the BRDF; the albedo when editAlbedo() is called. */
  set: (w: Record<string, number>) => Record<string, number>;
  /** The server's albedo for the current weights, uploaded; resolves when the page shows it. */
  editAlbedo: () => Promise<void>;
}

export function bindTraits(panel: HTMLElement, skin: SkinRenderer, endpoint: string): TraitControls {
  const names = skin.model.scene.traits!.names;
  const status = panel.querySelector("#albedo-status") as HTMLElement;
  const sliders: Record<string, HTMLInputElement> = {};
  const outputs: Record<string, HTMLElement> = {};
  panel.hidden = false;
  for (const name of names) {
    const label = document.createElement("label");
    const input = document.createElement("input");
    Object.assign(input, { type: "range", min: "-1", max: "1", step: String(STEP), value: "0", className: "trait" });
    input.dataset.trait = name;
    const out = document.createElement("span");
    out.textContent = "+0.00";
    label.append(`${name} `, input, " ", out);
    panel.append(label);
    sliders[name] = input;
    outputs[name] = out;
  }
  const weights = () => Object.fromEntries(names.map((n) => [n, Number(sliders[n].value)]));

  /** The weight `name` may take with the others as they are: |w| <= 1 - sum of the others' |w|, on the step grid. */
  function clampOne(name: string, w: number) {
    const others = names.filter((n) => n !== name).reduce((s, n) => s + Math.abs(Number(sliders[n].value)), 0);
    const room = Math.max(0, 1 - others);
    return Math.sign(w) * Math.floor(Math.min(Math.abs(w), room) / STEP + 1e-6) * STEP;
  }
  function show(name: string, w: number) {
    sliders[name].value = String(w);
    const v = Number(sliders[name].value);  // the slider's own rounding to its step
    outputs[name].textContent = `${v >= 0 ? "+" : ""}${v.toFixed(2)}`;
  }
  let seq = 0;
  async function editAlbedo() {
    const mine = ++seq;
    const w = weights();
    const q = names.filter((n) => w[n] !== 0).map((n) => `${encodeURIComponent(n)}=${w[n].toFixed(4)}`).join("&");
    status.textContent = "albedo: editing…";
    const t0 = performance.now();
    const r = await fetch(`${endpoint}?${q}`);
    if (!r.ok) {
      const msg = (await r.json().catch(() => ({ error: `HTTP ${r.status}` }))).error;
      status.textContent = `albedo: ${msg}`;
      throw new Error(msg);
    }
    const buf = await r.arrayBuffer();
    if (mine !== seq) return;  // a later release is on its way
    skin.setAlbedo(buf);
    status.textContent = `albedo: edited (${((performance.now() - t0) / 1000).toFixed(1)} s)`;
  }
  for (const name of names) {
    sliders[name].addEventListener("input", () => {
      show(name, clampOne(name, Number(sliders[name].value)));
      skin.setTraitWeights(weights());
    });
    sliders[name].addEventListener("change", () => { editAlbedo().catch((e) => console.warn(`faceskin: ${e.message}`)); });
  }
  return {
    weights,
    set: (w) => {
      for (const n of names) show(n, 0);
      for (const n of names) if (w[n] !== undefined) show(n, clampOne(n, w[n]));
      skin.setTraitWeights(weights());
      return weights();
    },
    editAlbedo,
  };
}
