// A graph file as the text people write: every edit changes the text at one JSON location
// (found with jsonc-parser's syntax tree), so that the rest keeps its key order and formatting
// byte for byte. New values are written on one line, as people write connections and blocks.
import {
  findNodeAtLocation,
  parse,
  parseTree,
  type JSONPath,
  type Node as JsonNode,
  type ParseError,
} from "jsonc-parser";

export interface Block {
  type: string;
  params?: Record<string, unknown>;
  description?: string;
}
export interface Graph {
  format?: string;
  simulation?: Record<string, unknown>;
  blocks?: Record<string, Block>;
  connections?: { from: string; to: string }[];
  layout?: Record<string, [number, number]>;
  [key: string]: unknown;
}

export function parseGraph(text: string): Graph | null {
  const errors: ParseError[] = [];
  const g = parse(text, errors, { allowTrailingComma: false, disallowComments: true });
  return g && typeof g === "object" && !Array.isArray(g) ? (g as Graph) : null;
}

/// `v` as JSON on one line, spaced as people write it: {"a": 1, "b": [1, 2]}.
export function compact(v: unknown): string {
  if (Array.isArray(v)) return `[${v.map(compact).join(", ")}]`;
  if (v && typeof v === "object")
    return `{${Object.entries(v as Record<string, unknown>)
      .filter(([, x]) => x !== undefined)
      .map(([k, x]) => `${JSON.stringify(k)}: ${compact(x)}`)
      .join(", ")}}`;
  return JSON.stringify(v);
}

function indentAt(text: string, offset: number): string {
  const start = text.lastIndexOf("\n", offset - 1) + 1;
  return /^[ \t]*/.exec(text.slice(start))![0];
}

/// `entry` put at the end of the object or array `node`: on a line of its own with the last
/// member's indentation where that member stands on its own line, else after ", ".
function appendTo(text: string, node: JsonNode, entry: string): string {
  const kids = node.children ?? [];
  const end = node.offset + node.length - 1; // the closing bracket
  if (kids.length === 0) {
    if (!text.slice(node.offset + 1, end).includes("\n"))
      return text.slice(0, node.offset + 1) + entry + text.slice(end);
    const outer = indentAt(text, node.offset);
    return `${text.slice(0, node.offset + 1)}\n${outer}  ${entry}\n${outer}${text.slice(end)}`;
  }
  const last = kids[kids.length - 1];
  const at = last.offset + last.length;
  const multiline = text.slice(node.offset, last.offset).includes("\n");
  const sep = multiline ? `,\n${indentAt(text, last.offset)}` : ", ";
  return text.slice(0, at) + sep + entry + text.slice(at);
}

/// Removes an object's member or an array's element with the separator before it (or, for the
/// first one, after it).
function remove(text: string, node: JsonNode): string {
  const item = node.parent?.type === "property" ? node.parent : node;
  const container = item.parent;
  if (!container) return text;
  const kids = container.children ?? [];
  const i = kids.indexOf(item);
  if (i > 0) {
    const prev = kids[i - 1];
    return text.slice(0, prev.offset + prev.length) + text.slice(item.offset + item.length);
  }
  if (kids.length > 1) return text.slice(0, item.offset) + text.slice(kids[1].offset);
  return text.slice(0, container.offset + 1) + text.slice(container.offset + container.length - 1);
}

/// The text with the value at `path` set (undefined: removed); what is not on the path keeps
/// its text.
export function setAt(text: string, path: JSONPath, value: unknown): string {
  const root = parseTree(text);
  if (!root) return text;
  const node = findNodeAtLocation(root, path);
  if (value === undefined) return node ? remove(text, node) : text;
  if (node) return text.slice(0, node.offset) + compact(value) + text.slice(node.offset + node.length);
  // Made in the nearest container on the path that exists.
  for (let i = path.length - 1; i >= 0; --i) {
    const parent = i === 0 ? root : findNodeAtLocation(root, path.slice(0, i));
    if (!parent) continue;
    let v: unknown = value;
    for (let k = path.length - 1; k > i; --k)
      v = typeof path[k] === "number" ? [v] : { [String(path[k])]: v };
    if (parent.type === "object") return appendTo(text, parent, `${JSON.stringify(String(path[i]))}: ${compact(v)}`);
    if (parent.type === "array") return appendTo(text, parent, compact(v));
    return text;
  }
  return text;
}

/// Appends `value` to the array at `path` (made when absent).
export function appendAt(text: string, path: JSONPath, value: unknown): string {
  const root = parseTree(text);
  const node = root && findNodeAtLocation(root, path);
  if (!node || node.type !== "array") return setAt(text, path, [value]);
  return appendTo(text, node, compact(value));
}

/// A pointer's tokens: "/blocks/a~1b/params" -> ["blocks", "a/b", "params"].
export function pointerTokens(pointer: string): string[] {
  if (!pointer) return [];
  return pointer
    .split("/")
    .slice(1)
    .map((t) => t.replace(/~1/g, "/").replace(/~0/g, "~"));
}

export const newGraphText = `{
  "format": "blockflow-graph/1",
  "description": "a new graph",
  "simulation": {"t_start": 0, "t_end": 10, "dt": 0.001, "solver": "rk4"},
  "blocks": {
    "source": {"type": "sine", "params": {"amplitude": 1, "omega": 1}},
    "sink": {"type": "csv_sink", "params": {"path": "out.csv", "inputs": ["u"]}}
  },
  "connections": [
    {"from": "source.y", "to": "sink.u"}
  ]
}
`;
