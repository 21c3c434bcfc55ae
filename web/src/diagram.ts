// From a graph document to React Flow's nodes and edges: each block's ports from the catalogue
// (a block whose inputs come from a parameter gets them from its value), positions from the
// graph's "layout" or, for blocks without one, from a layered layout (dagre).
import dagre from "@dagrejs/dagre";
import type { Edge, Node } from "@xyflow/react";
import type { BlockTypeDoc } from "./api";
import type { Graph } from "./graphtext";

export interface BlockData extends Record<string, unknown> {
  id: string;
  type: string;
  inputs: string[];
  outputs: string[];
  error?: string;
  selected?: boolean;
}

export const NODE_WIDTH = 170;
const PORT_HEIGHT = 18;

export function nodeHeight(d: { inputs: string[]; outputs: string[] }): number {
  return 34 + PORT_HEIGHT * Math.max(1, d.inputs.length, d.outputs.length);
}

/// The names of the inputs of a block of type `t` with `params`.
export function inputsOf(t: BlockTypeDoc | undefined, params: Record<string, unknown>): string[] {
  if (!t) return [];
  if (t.variable_ports) {
    const spec = t.params.find((p) => p.name === t.variable_ports);
    const v = params[t.variable_ports] ?? spec?.default;
    if (Array.isArray(v)) return v.map(String);
    if (typeof v === "number") return Array.from({ length: Math.max(0, v) }, (_, i) => `u${i}`);
    if (typeof v === "string") return Array.from({ length: v.length }, (_, i) => `u${i}`);
    return [];
  }
  return t.inputs.map((p) => p.name);
}

export function outputsOf(t: BlockTypeDoc | undefined): string[] {
  return t ? t.outputs.map((p) => p.name) : [];
}

function split(endpoint: string): [string, string] {
  const dot = endpoint.indexOf(".");
  return dot < 0 ? [endpoint, ""] : [endpoint.slice(0, dot), endpoint.slice(dot + 1)];
}

export interface Drawn {
  nodes: Node<BlockData>[];
  edges: Edge[];
}

/// Positions for every block: the layout's, else dagre's (left to right, along the signals).
export function positions(
  g: Graph,
  sizes: Map<string, { w: number; h: number }>,
): Map<string, { x: number; y: number }> {
  const blocks = Object.keys(g.blocks ?? {});
  const layout = g.layout ?? {};
  const out = new Map<string, { x: number; y: number }>();
  const missing = blocks.filter((b) => !Array.isArray(layout[b]));
  for (const b of blocks)
    if (Array.isArray(layout[b])) out.set(b, { x: layout[b][0], y: layout[b][1] });
  if (missing.length === 0) return out;
  if (missing.length > 2000) {
    // A grid in the blocks' order: dagre takes too long on graphs this large.
    const perRow = Math.ceil(Math.sqrt(missing.length));
    missing.forEach((b, i) =>
      out.set(b, { x: (i % perRow) * (NODE_WIDTH + 60), y: Math.floor(i / perRow) * 110 }),
    );
    return out;
  }
  // dagre places the blocks without a position among themselves only, so that placing a new
  // block (which gets a position) leaves the others where they were drawn.
  const unplaced = new Set(missing);
  const dg = new dagre.graphlib.Graph();
  dg.setGraph({ rankdir: "LR", nodesep: 30, ranksep: 70 });
  dg.setDefaultEdgeLabel(() => ({}));
  for (const b of missing) {
    const s = sizes.get(b) ?? { w: NODE_WIDTH, h: 60 };
    dg.setNode(b, { width: s.w, height: s.h });
  }
  for (const c of g.connections ?? []) {
    const [from] = split(c.from);
    const [to] = split(c.to);
    if (unplaced.has(from) && unplaced.has(to) && from !== to) dg.setEdge(from, to);
  }
  dagre.layout(dg);
  for (const b of missing) {
    const n = dg.node(b);
    out.set(b, { x: n.x - n.width / 2, y: n.y - n.height / 2 });
  }
  return out;
}

export function draw(
  g: Graph,
  types: Map<string, BlockTypeDoc>,
  widths: Map<number, number>,
  errorBlock: string | null,
  errorMessage: string,
  errorConnection: number | null,
): Drawn {
  const blocks = g.blocks ?? {};
  const data = new Map<string, BlockData>();
  const sizes = new Map<string, { w: number; h: number }>();
  for (const [id, b] of Object.entries(blocks)) {
    const t = types.get(b?.type);
    const d: BlockData = {
      id,
      type: b?.type ?? "?",
      inputs: inputsOf(t, b?.params ?? {}),
      outputs: outputsOf(t),
      error: errorBlock === id ? errorMessage : undefined,
    };
    data.set(id, d);
    sizes.set(id, { w: NODE_WIDTH, h: nodeHeight(d) });
  }
  const at = positions(g, sizes);
  const nodes: Node<BlockData>[] = [];
  for (const [id, d] of data)
    nodes.push({
      id,
      type: "block",
      position: at.get(id) ?? { x: 0, y: 0 },
      data: d,
      width: NODE_WIDTH,
      height: nodeHeight(d),
    });
  const edges: Edge[] = (g.connections ?? []).map((c, i) => {
    const [from, out] = split(c.from ?? "");
    const [to, inp] = split(c.to ?? "");
    const w = widths.get(i);
    return {
      id: `c${i}`,
      source: from,
      sourceHandle: `out:${out}`,
      target: to,
      targetHandle: `in:${inp}`,
      label: w !== undefined && w !== 1 ? `${w}` : undefined,
      className: errorConnection === i ? "bad" : undefined,
      style: { strokeWidth: w !== undefined && w > 1 ? 1.5 + Math.min(3, Math.log2(w)) : 1.5 },
      data: { index: i },
    };
  });
  return { nodes, edges };
}
