// The workbench page: a graph file drawn as a diagram (React Flow), edited through its text,
// checked by the engine after every edit, run with a progress bar, and its sinks plotted (uPlot);
// studies run and summarised. Everything it knows comes from the HTTP API of `blockflow serve`.
import "@xyflow/react/dist/style.css";
import "uplot/dist/uPlot.min.css";
import "./style.css";
import {
  Background,
  Controls,
  Handle,
  MiniMap,
  Position,
  ReactFlow,
  ReactFlowProvider,
  applyNodeChanges,
  type Connection,
  type Edge,
  type Node,
  type NodeChange,
  type NodeProps,
  type Viewport,
  useReactFlow,
} from "@xyflow/react";
import { memo, useCallback, useEffect, useMemo, useRef, useState } from "react";
import { createRoot } from "react-dom/client";
import {
  api,
  ApiError,
  type Accuracy,
  type BlockTypeDoc,
  type Catalogue,
  type RunProgress,
  type RunSummary,
  type Verdict,
} from "./api";
import { draw, NODE_WIDTH, type BlockData } from "./diagram";
import {
  appendAt,
  compact,
  newGraphText,
  parseGraph,
  pointerTokens,
  setAt,
  type Graph,
} from "./graphtext";
import { Plot, StudyPlot } from "./Plot";

// ---- the block as drawn ----------------------------------------------------------------------

const BlockNode = memo(({ data, selected }: NodeProps<Node<BlockData>>) => (
  <div
    className={`block${data.error ? " bad" : ""}${selected ? " chosen" : ""}`}
    style={{ width: NODE_WIDTH }}
    title={data.error ?? `${data.id}: ${data.type}`}
    data-block={data.id}
  >
    <div className="block-title">
      <b>{data.id}</b> <span>{data.type}</span>
    </div>
    <div className="ports">
      <div>
        {data.inputs.map((p) => (
          <div key={p} className="port in">
            <Handle type="target" position={Position.Left} id={`in:${p}`} />
            {p}
          </div>
        ))}
      </div>
      <div>
        {data.outputs.map((p) => (
          <div key={p} className="port out">
            {p}
            <Handle type="source" position={Position.Right} id={`out:${p}`} />
          </div>
        ))}
      </div>
    </div>
  </div>
));
const nodeTypes = { block: BlockNode };
/// From this many blocks on a graph opens at its first block instead of fitting the view.
const LARGE = 1000;

// ---- parameters ------------------------------------------------------------------------------

/// A parameter's field, typed by its JSON Schema (the block type's declaration): a checkbox for
/// a boolean, a list for a choice, a number field with the declared limits for a number or an
/// integer, and JSON text for anything else (an array, an object, a value of several shapes).
function ParamField({ name, value, def, doc, schema, error, onChange }: {
  name: string;
  value: unknown;
  def: unknown;
  doc: string;
  schema?: any;
  error?: string;
  onChange: (v: unknown) => void;
}) {
  const shown = value === undefined ? "" : compact(value);
  const [text, setText] = useState(shown);
  useEffect(() => setText(shown), [shown]);
  const commit = () => {
    if (text.trim() === "") return onChange(undefined);
    try {
      onChange(JSON.parse(text));
    } catch {
      onChange(text); // a bare word is a string, as with --set
    }
  };
  const kind = schema?.type ?? typeof (value ?? def);
  const choices: string[] | undefined = Array.isArray(schema?.enum) ? schema.enum : undefined;
  const numeric = kind === "number" || kind === "integer";
  return (
    <div className={`param${error ? " bad" : ""}`} data-param={name}>
      <label>
        <span className="name">{name}</span>
        {kind === "boolean" ? (
          <input
            type="checkbox"
            checked={Boolean(value ?? def)}
            onChange={(e) => onChange(e.target.checked)}
          />
        ) : choices ? (
          <select
            value={String(value ?? def ?? "")}
            onChange={(e) => onChange(e.target.value)}
          >
            {def === undefined && <option value="">(required)</option>}
            {choices.map((c) => (
              <option key={c} value={c}>
                {c}
              </option>
            ))}
          </select>
        ) : (
          <input
            type={numeric ? "number" : "text"}
            step={kind === "integer" ? 1 : numeric ? "any" : undefined}
            min={numeric ? (schema?.minimum ?? schema?.exclusiveMinimum) : undefined}
            max={numeric ? (schema?.maximum ?? schema?.exclusiveMaximum) : undefined}
            value={text}
            placeholder={def === undefined ? "(required)" : JSON.stringify(def)}
            onChange={(e) => setText(e.target.value)}
            onBlur={commit}
            onKeyDown={(e) => e.key === "Enter" && commit()}
          />
        )}
      </label>
      <div className="doc">{doc}</div>
      {error && <div className="error-text">{error}</div>}
    </div>
  );
}

function Inspector({ id, graph, type, schema, error, onParam }: {
  id: string;
  graph: Graph;
  type?: BlockTypeDoc;
  schema: any;
  error: { pointer: string; message: string } | null;
  onParam: (name: string, v: unknown) => void;
}) {
  const block = graph.blocks?.[id];
  if (!block) return null;
  // The form comes from the JSON Schema of the type's parameters; the catalogue adds the docs.
  const props: Record<string, any> = schema?.definitions?.params?.[block.type]?.properties ?? {};
  const names = Object.keys(props).length ? Object.keys(props) : (type?.params ?? []).map((p) => p.name);
  const tokens = error ? pointerTokens(error.pointer) : [];
  const paramError = (name: string) =>
    error && tokens[0] === "blocks" && tokens[1] === id && tokens[2] === "params" &&
    (tokens[3] === name || (tokens.length === 3 && error.message.includes(`'${name}'`)))
      ? error.message
      : undefined;
  return (
    <div className="inspector">
      <h3>
        {id} <span className="muted">{block.type}</span>
      </h3>
      <p className="doc">{type?.doc ?? "unknown type"}</p>
      {type && type.origin !== "built-in" && <p className="muted">from plugin {type.origin}</p>}
      {names.map((n) => (
        <ParamField
          key={n}
          name={n}
          value={block.params?.[n]}
          def={props[n]?.default}
          doc={props[n]?.description ?? ""}
          schema={props[n]}
          error={paramError(n)}
          onChange={(v) => onParam(n, v)}
        />
      ))}
      {type && (
        <div className="portdocs">
          {type.inputs.map((p) => (
            <div key={p.name}>
              in <b>{p.name}</b> [{p.width}]: {p.doc}
            </div>
          ))}
          {type.outputs.map((p) => (
            <div key={p.name}>
              out <b>{p.name}</b> [{p.width}]: {p.doc}
            </div>
          ))}
        </div>
      )}
    </div>
  );
}

// ---- files -----------------------------------------------------------------------------------

function FileBrowser({ onOpen, onClose }: { onOpen: (path: string) => void; onClose: () => void }) {
  const [dir, setDir] = useState("");
  const [entries, setEntries] = useState<{ name: string; type: string }[]>([]);
  const [error, setError] = useState("");
  useEffect(() => {
    api
      .get<{ entries: { name: string; type: string }[] }>(`/api/files/${dir}`)
      .then((r) => {
        setEntries(r.entries);
        setError("");
      })
      .catch((e) => setError(e.message));
  }, [dir]);
  const up = dir.includes("/") ? dir.slice(0, dir.lastIndexOf("/")) : "";
  return (
    <div className="dialog" role="dialog">
      <div className="dialog-head">
        <b>Open from the root: /{dir}</b>
        <button onClick={onClose}>close</button>
      </div>
      {error && <div className="error-text">{error}</div>}
      <ul className="files">
        {dir && (
          <li>
            <a onClick={() => setDir(up)}>..</a>
          </li>
        )}
        {entries.map((e) => (
          <li key={e.name}>
            <a
              onClick={() =>
                e.type === "folder" ? setDir(dir ? `${dir}/${e.name}` : e.name) : onOpen(dir ? `${dir}/${e.name}` : e.name)
              }
            >
              {e.type === "folder" ? `${e.name}/` : e.name}
            </a>
          </li>
        ))}
      </ul>
    </div>
  );
}

// ---- the page --------------------------------------------------------------------------------

interface RunEntry {
  id: string;
  label: string;
  summary?: RunSummary;
  progress?: RunProgress;
}

function follow(kind: "runs" | "studies", id: string, onProgress: (p: RunProgress) => void,
                onDone: (s: any) => void) {
  const es = api.events(`/api/${kind}/${id}/events`);
  es.addEventListener("progress", (e) => onProgress(JSON.parse((e as MessageEvent).data)));
  es.addEventListener("done", (e) => {
    es.close();
    onDone(JSON.parse((e as MessageEvent).data));
  });
  es.onerror = () => {
    es.close();
    api.get<any>(`/api/${kind}/${id}`).then((s) => s.status !== "running" && onDone(s));
  };
  return es;
}

function ProgressBar({ p, onStop }: { p: RunProgress; onStop: () => void }) {
  const f = Math.max(0, Math.min(1, p.fraction ?? 0));
  const text =
    p.total !== undefined
      ? `${p.done}/${p.total} runs, ${p.failed ?? 0} failed`
      : `t = ${(p.t ?? 0).toPrecision(4)} / ${p.t_end} s, ` +
        `${p.steps_per_second ? p.steps_per_second.toPrecision(3) : "?"} steps/s`;
  return (
    <div className="progress" data-fraction={f}>
      <div className="bar">
        <div style={{ width: `${f * 100}%` }} />
      </div>
      <span>
        {Math.round(f * 100)}% {text}
      </span>
      <button onClick={onStop} className="stop">
        stop
      </button>
    </div>
  );
}

function MetricsTable({ reports }: { reports: Record<string, any> }) {
  const rows = Object.entries(reports).filter(([, r]) => r?.type === "metrics");
  if (rows.length === 0) return null;
  const num = (v: unknown) => (typeof v === "number" ? v.toExponential(3) : "-");
  return (
    <table className="metrics">
      <thead>
        <tr>
          <th>metrics</th>
          <th>estimate</th>
          <th>reference</th>
          <th>max|error|</th>
          <th>rmse</th>
          <th>bias</th>
          <th>lag</th>
        </tr>
      </thead>
      <tbody>
        {rows.flatMap(([id, r]) =>
          (r.elements ?? []).map((e: any, i: number) => (
            <tr key={`${id}${i}`}>
              <td>{i === 0 ? id : ""}</td>
              <td>{e.estimate}</td>
              <td>{e.reference}</td>
              <td>{num(e.max_abs_error)}</td>
              <td>{num(e.rmse)}</td>
              <td>{num(e.bias)}</td>
              <td>{num(e.lag)}</td>
            </tr>
          )),
        )}
      </tbody>
    </table>
  );
}

/// The run's accuracy figures, as the CLI's `accuracy:` line gives them.
function AccuracyLine({ a }: { a: Accuracy }) {
  const tolerance = a.variable_step ? ` (rtol ${a.rtol}, atol ${a.atol})` : "";
  const error = a.variable_step
    ? `achieved ${a.error_estimate.toPrecision(2)} of the tolerance`
    : `estimated error ${a.error_estimate.toPrecision(2)} of the state's scale`;
  return (
    <div className="accuracy" title={a.error_kind}>
      accuracy: {a.solver}
      {tolerance}: {a.steps} steps
      {a.variable_step ? `, ${a.rejected_steps} rejected` : ""}, {a.evaluations} evaluations
      {a.jacobians > 0 ? `, ${a.jacobians} Jacobians` : ""}
      {a.worst_block !== null
        ? `; ${error} (worst: block '${a.worst_block}' state ${a.worst_state})`
        : ""}
    </div>
  );
}

function Results({ runs, current }: { runs: RunEntry[]; current: RunEntry }) {
  const [compare, setCompare] = useState("");
  const s = current.summary;
  if (!s) return null;
  const other = runs.find((r) => r.id === compare && r.summary?.status !== "failed");
  const t = s.timings ?? {};
  return (
    <div className="results">
      <div className="summary">
        <b>run {s.id}</b>: {s.status}
        {s.error ? `: ${s.error}` : ""}
        {s.steps !== undefined && (
          <>
            {" "}
            — {s.steps} steps of {s.solver} to t = {s.t_final}, {t.simulate_seconds?.toPrecision(3)} s
            {t.steps_per_second ? `, ${Number(t.steps_per_second).toPrecision(3)} steps/s` : ""},
            {" "}out {s.out_dir}
          </>
        )}
        {runs.length > 1 && (
          <label>
            {" "}
            compare with{" "}
            <select value={compare} onChange={(e) => setCompare(e.target.value)}>
              <option value="">(none)</option>
              {runs
                .filter((r) => r.id !== current.id && r.summary)
                .map((r) => (
                  <option key={r.id} value={r.id}>
                    {r.label}
                  </option>
                ))}
            </select>
          </label>
        )}
      </div>
      {s.accuracy && <AccuracyLine a={s.accuracy} />}
      {(s.warnings ?? []).map((w, i) => (
        <div key={i} className="error-text warning">
          {w}
        </div>
      ))}
      {s.reports && <MetricsTable reports={s.reports} />}
      {(s.sinks ?? []).map((k) => (
        <Plot
          key={`${s.id}-${k.id}`}
          sink={k.id}
          columns={k.columns.slice(1)}
          runs={[
            { run: s.id, label: current.label, columns: k.columns },
            ...(other?.summary?.sinks ?? [])
              .filter((o) => o.id === k.id)
              .map((o) => ({ run: other!.id, label: other!.label, columns: o.columns })),
          ]}
        />
      ))}
      <details>
        <summary>run summary (JSON)</summary>
        <pre>{JSON.stringify(s, null, 2)}</pre>
      </details>
    </div>
  );
}

function Studies() {
  const [path, setPath] = useState("");
  const [browsing, setBrowsing] = useState(false);
  const [id, setId] = useState("");
  const [progress, setProgress] = useState<RunProgress | null>(null);
  const [done, setDone] = useState<any>(null);
  const [runs, setRuns] = useState<{ columns: string[]; rows: any[][] } | null>(null);
  const [sort, setSort] = useState<{ col: number; up: boolean }>({ col: 0, up: true });
  const [error, setError] = useState("");
  const [metric, setMetric] = useState("");
  const [x, setX] = useState("");
  const [series, setSeries] = useState("");

  const start = async () => {
    setError("");
    setDone(null);
    setRuns(null);
    try {
      const r = await api.post<{ id: string }>("/api/studies", { path });
      setId(r.id);
      setProgress({ fraction: 0, done: 0, total: 0 });
      follow("studies", r.id, setProgress, async (s) => {
        setProgress(null);
        setDone(s);
        setRuns(await api.get(`/api/studies/${r.id}/runs`));
        const p = s.summary?.points?.[0];
        if (p) {
          const keys = Object.keys(p.keys);
          setMetric(Object.keys(p.metrics)[0] ?? "");
          setX(keys[0] ?? "");
          setSeries(keys[1] ?? "");
        }
      });
    } catch (e: any) {
      setError(e.message);
    }
  };
  const points: any[] = done?.summary?.points ?? [];
  const keys = points[0] ? Object.keys(points[0].keys) : [];
  const metrics = points[0] ? Object.keys(points[0].metrics) : [];
  const sorted = useMemo(() => {
    if (!runs) return [];
    const rows = [...runs.rows];
    rows.sort((a, b) => {
      const u = a[sort.col], v = b[sort.col];
      const c = typeof u === "number" && typeof v === "number" ? u - v : String(u).localeCompare(String(v));
      return sort.up ? c : -c;
    });
    return rows;
  }, [runs, sort]);
  return (
    <div className="studies">
      <div className="toolbar">
        <input value={path} onChange={(e) => setPath(e.target.value)} placeholder="study file under the root" size={50} />
        <button onClick={() => setBrowsing(true)}>browse…</button>
        <button onClick={start} disabled={!path || !!progress}>
          run study
        </button>
      </div>
      {browsing && (
        <FileBrowser
          onOpen={(p) => {
            setPath(p);
            setBrowsing(false);
          }}
          onClose={() => setBrowsing(false)}
        />
      )}
      {error && <div className="error-text">{error}</div>}
      {progress && <ProgressBar p={progress} onStop={() => api.del(`/api/studies/${id}`)} />}
      {done && (
        <div className="summary">
          <b>study {done.id}</b>: {done.status} — {done.done} runs, {done.failed} failed, {done.seconds?.toPrecision?.(3)} s
          {done.error ? `: ${done.error}` : ""}
        </div>
      )}
      {points.length > 0 && (
        <>
          <div className="toolbar">
            metric{" "}
            <select value={metric} onChange={(e) => setMetric(e.target.value)}>
              {metrics.map((m) => (
                <option key={m}>{m}</option>
              ))}
            </select>{" "}
            against{" "}
            <select value={x} onChange={(e) => setX(e.target.value)}>
              {keys.map((k) => (
                <option key={k}>{k}</option>
              ))}
            </select>{" "}
            a line per{" "}
            <select value={series} onChange={(e) => setSeries(e.target.value)}>
              <option value="">(one line)</option>
              {keys.filter((k) => k !== x).map((k) => (
                <option key={k}>{k}</option>
              ))}
            </select>
          </div>
          <StudyPlot points={points} metric={metric} x={x} series={series} />
        </>
      )}
      {runs && (
        <table className="runs">
          <thead>
            <tr>
              {runs.columns.map((c, i) => (
                <th key={c} onClick={() => setSort({ col: i, up: sort.col === i ? !sort.up : true })}>
                  {c}
                  {sort.col === i ? (sort.up ? " ▲" : " ▼") : ""}
                </th>
              ))}
            </tr>
          </thead>
          <tbody>
            {sorted.map((r, i) => (
              <tr key={i}>
                {r.map((v, k) => (
                  <td key={k}>{typeof v === "number" ? Number(v.toPrecision(6)) : v}</td>
                ))}
              </tr>
            ))}
          </tbody>
        </table>
      )}
    </div>
  );
}

function Workbench() {
  const [catalogue, setCatalogue] = useState<Catalogue | null>(null);
  const [schema, setSchema] = useState<any>(null);
  const [path, setPath] = useState<string>(new URLSearchParams(location.search).get("graph") ?? "");
  const [text, setText] = useState<string>("");
  const [saved, setSaved] = useState<string>("");
  const [verdict, setVerdict] = useState<Verdict | null>(null);
  const [selected, setSelected] = useState<string | null>(null);
  const [browsing, setBrowsing] = useState(false);
  const [tab, setTab] = useState<"graph" | "studies">("graph");
  const [runs, setRuns] = useState<RunEntry[]>([]);
  const [current, setCurrent] = useState<string>("");
  const [message, setMessage] = useState("");
  const [filter, setFilter] = useState("");
  const [nodes, setNodes] = useState<Node<BlockData>[]>([]);
  const flowWrap = useRef<HTMLDivElement>(null);

  useEffect(() => {
    api.get<Catalogue>("/api/blocks").then(setCatalogue);
    api.get<any>("/api/schema").then(setSchema);
    if (path) open(path);
    else setText(newGraphText);
  }, []);

  const types = useMemo(
    () => new Map((catalogue?.types ?? []).map((t) => [t.name, t] as [string, BlockTypeDoc])),
    [catalogue],
  );
  const graph = useMemo(() => parseGraph(text), [text]);

  // Every edit is checked by the engine: the verdict and the words of `blockflow validate`.
  useEffect(() => {
    if (!text) return;
    const handle = setTimeout(() => {
      api
        .post<Verdict>("/api/validate", { graph: text, ...(path ? { path } : {}) })
        .then(setVerdict)
        .catch((e) => setVerdict({ ok: false, error: { file: "", pointer: "", message: e.message, line: e.message } }));
    }, 150);
    return () => clearTimeout(handle);
  }, [text, path]);

  const error = verdict && !verdict.ok ? verdict.error! : null;
  const tokens = error ? pointerTokens(error.pointer) : [];
  const errorBlock = tokens[0] === "blocks" && tokens[1] ? tokens[1] : null;
  const errorConnection = tokens[0] === "connections" && tokens[1] ? Number(tokens[1]) : null;
  const widths = useMemo(
    () => new Map((verdict?.connections ?? []).map((c) => [c.index, c.width] as [number, number])),
    [verdict],
  );
  const drawn = useMemo(
    () =>
      graph
        ? draw(graph, types, widths, errorBlock, error?.message ?? "", errorConnection)
        : { nodes: [], edges: [] },
    [graph, types, widths, errorBlock, error?.message, errorConnection],
  );
  useEffect(() => setNodes(drawn.nodes), [drawn.nodes]);

  // A large graph: React Flow gets the blocks in and around the view (and their neighbours, for
  // the connections that leave it), found from the positions as the view moves.
  const large = drawn.nodes.length > LARGE;
  const start = useMemo(
    () =>
      large && drawn.nodes[0]
        ? { x: 60 - drawn.nodes[0].position.x, y: 60 - drawn.nodes[0].position.y, zoom: 1 }
        : { x: 0, y: 0, zoom: 1 },
    [large, path],
  );
  const [view, setView] = useState<Viewport>(start);
  useEffect(() => setView(start), [start]);
  const shown = useMemo(() => {
    if (!large) return { nodes, edges: drawn.edges };
    const w = flowWrap.current?.clientWidth ?? 1600, h = flowWrap.current?.clientHeight ?? 1000;
    const x0 = -view.x / view.zoom - w / view.zoom / 2, x1 = x0 + (2 * w) / view.zoom;
    const y0 = -view.y / view.zoom - h / view.zoom / 2, y1 = y0 + (2 * h) / view.zoom;
    const ids = new Set<string>();
    for (const n of nodes)
      if (n.position.x + NODE_WIDTH >= x0 && n.position.x <= x1 && n.position.y + 200 >= y0 && n.position.y <= y1)
        ids.add(n.id);
    const around = new Set(ids);
    for (const e of drawn.edges)
      if (ids.has(e.source) || ids.has(e.target)) {
        around.add(e.source);
        around.add(e.target);
      }
    return {
      nodes: nodes.filter((n) => around.has(n.id)),
      edges: drawn.edges.filter((e) => around.has(e.source) && around.has(e.target)),
    };
  }, [large, nodes, drawn.edges, view]);

  async function open(p: string) {
    try {
      const t = await api.text(`/api/files/${p}`);
      setPath(p);
      setText(t);
      setSaved(t);
      setSelected(null);
      setBrowsing(false);
      history.replaceState(null, "", `?token=${new URLSearchParams(location.search).get("token")}&graph=${encodeURIComponent(p)}`);
    } catch (e: any) {
      setMessage(e.message);
    }
  }
  async function save(as?: string) {
    const target = as ?? path;
    if (!target) return;
    try {
      await api.put(`/api/files/${target}`, text);
      setPath(target);
      setSaved(text);
      setMessage(`saved ${target}`);
    } catch (e: any) {
      setMessage(e.message);
    }
  }

  const edit = (f: (t: string) => string) => setText((t) => f(t));

  const onNodesChange = useCallback((changes: NodeChange<Node<BlockData>>[]) => {
    setNodes((ns) => applyNodeChanges(changes, ns));
    for (const c of changes) if (c.type === "select" && c.selected) setSelected(c.id);
  }, []);
  const onNodeDragStop = useCallback((_: unknown, node: Node, moved: Node[]) => {
    edit((t) => {
      for (const n of moved.length ? moved : [node])
        t = setAt(t, ["layout", n.id], [Math.round(n.position.x), Math.round(n.position.y)]);
      return t;
    });
  }, []);
  const onConnect = useCallback(
    (c: Connection) => {
      const from = `${c.source}.${(c.sourceHandle ?? "").replace(/^out:/, "")}`;
      const to = `${c.target}.${(c.targetHandle ?? "").replace(/^in:/, "")}`;
      edit((t) => appendAt(t, ["connections"], { from, to }));
    },
    [],
  );
  // One edit for what one Delete removes: the selected connections, the selected blocks and
  // every connection of theirs (React Flow reports a removed block's connections as removed too).
  const remove = ({ nodes: ns, edges: es }: { nodes: Node[]; edges: Edge[] }) =>
    edit((t) => {
      const g = parseGraph(t);
      const conns = g?.connections ?? [];
      const gone = new Set(ns.map((n) => n.id));
      const drop = new Set(es.map((e) => (e.data as { index: number }).index));
      conns.forEach((c, i) => {
        if (gone.has(String(c.from ?? "").split(".")[0]) || gone.has(String(c.to ?? "").split(".")[0]))
          drop.add(i);
      });
      for (const i of [...drop].sort((a, b) => b - a)) t = setAt(t, ["connections", i], undefined);
      for (const id of gone) {
        t = setAt(t, ["blocks", id], undefined);
        if (g?.layout?.[id]) t = setAt(t, ["layout", id], undefined);
      }
      // A layout left empty goes, so that adding and removing a block leaves the file as it was.
      const layout = parseGraph(t)?.layout;
      if (layout && Object.keys(layout).length === 0) t = setAt(t, ["layout"], undefined);
      return t;
    });
  const addBlock = (type: string, at?: { x: number; y: number }) => {
    const blocks = graph?.blocks ?? {};
    let n = 1;
    const base = type.replace(/_(sink|source)$/, "");
    while (blocks[`${base}${n}`]) ++n;
    const id = `${base}${n}`;
    // Dropped where the palette's type was let go, else right of the diagram, at its top.
    const right = nodes.reduce((m, n) => Math.max(m, n.position.x + NODE_WIDTH), 0);
    const top = nodes.reduce((m, n) => Math.min(m, n.position.y), Infinity);
    const pos = at ?? { x: right + 60, y: Number.isFinite(top) ? top : 40 };
    edit((t) => setAt(setAt(t, ["blocks", id], { type }), ["layout", id], [Math.round(pos.x), Math.round(pos.y)]));
    setSelected(id);
  };

  const startRun = async () => {
    setMessage("");
    try {
      const r = await api.post<{ id: string }>("/api/runs", { graph: text, ...(path ? { path } : {}) });
      const entry: RunEntry = { id: r.id, label: `run ${r.id}${path ? ` (${path})` : ""}`, progress: { fraction: 0 } };
      setRuns((rs) => [...rs, entry]);
      setCurrent(r.id);
      const update = (u: Partial<RunEntry>) =>
        setRuns((rs) => rs.map((x) => (x.id === r.id ? { ...x, ...u } : x)));
      follow("runs", r.id, (p) => update({ progress: p }), (s) => update({ summary: s, progress: undefined }));
    } catch (e: any) {
      setMessage(e instanceof ApiError ? e.message : String(e));
    }
  };
  const run = runs.find((r) => r.id === current);
  const palette = (catalogue?.types ?? []).filter(
    (t) => !filter || t.name.includes(filter) || t.doc.toLowerCase().includes(filter.toLowerCase()),
  );
  const flow = useReactFlow();

  return (
    <div className="page">
      <header>
        <b className="brand">blockflow workbench</b>
        <nav>
          <button className={tab === "graph" ? "on" : ""} onClick={() => setTab("graph")}>graph</button>
          <button className={tab === "studies" ? "on" : ""} onClick={() => setTab("studies")}>studies</button>
        </nav>
        {tab === "graph" && (
          <>
            <button onClick={() => setBrowsing(true)}>open…</button>
            <button onClick={() => { setPath(""); setText(newGraphText); setSaved(""); }}>new</button>
            <button onClick={() => save()} disabled={!path || text === saved}>save</button>
            <button onClick={() => { const p = prompt("save as (a path under the root)", path || "graphs/new.json"); if (p) save(p); }}>save as…</button>
            <span className="path">{path || "(unsaved)"}{text !== saved ? " *" : ""}</span>
            <button className="run" onClick={startRun} disabled={!verdict?.ok || !!run?.progress}>run</button>
          </>
        )}
      </header>
      {browsing && <FileBrowser onOpen={open} onClose={() => setBrowsing(false)} />}
      {tab === "studies" ? (
        <Studies />
      ) : (
        <div className="main">
          <aside className="palette">
            <input placeholder="find a block type" value={filter} onChange={(e) => setFilter(e.target.value)} />
            {palette.map((t) => (
              <div
                key={t.name}
                className="type"
                draggable
                onDragStart={(e) => e.dataTransfer.setData("application/blockflow-type", t.name)}
                onDoubleClick={() => addBlock(t.name)}
                title={`${t.doc}${t.origin !== "built-in" ? `\nfrom plugin ${t.origin}` : ""}\n(double-click or drag to add)`}
                data-type={t.name}
              >
                <b>{t.name}</b>
                {t.origin !== "built-in" && <span className="plugin">plugin</span>}
                <div className="doc">{t.doc}</div>
              </div>
            ))}
            {(catalogue?.not_loaded ?? []).map((f) => (
              <div key={f.file} className="error-text">not loaded: {f.file}: {f.reason}</div>
            ))}
          </aside>
          <section className="canvas-and-results">
            <div className={`verdict ${verdict?.ok ? "ok" : "bad"}`} data-ok={verdict ? String(verdict.ok) : ""}>
              {verdict ? (verdict.ok ? verdict.line : error?.line) : "checking…"}
              {message && <span className="message"> — {message}</span>}
            </div>
            <div
              className="canvas"
              ref={flowWrap}
              onDragOver={(e) => e.preventDefault()}
              onDrop={(e) => {
                const t = e.dataTransfer.getData("application/blockflow-type");
                if (t) addBlock(t, flow.screenToFlowPosition({ x: e.clientX, y: e.clientY }));
              }}
            >
              {graph && (nodes.length > 0 || drawn.nodes.length === 0) ? (
                <ReactFlow
                  key={path || "new"}
                  nodes={shown.nodes}
                  edges={shown.edges}
                  onMove={large ? (_, vp) => setView(vp) : undefined}
                  nodeTypes={nodeTypes}
                  onNodesChange={onNodesChange}
                  onNodeDragStop={onNodeDragStop}
                  onConnect={onConnect}
                  onDelete={remove}
                  onPaneClick={() => setSelected(null)}
                  onlyRenderVisibleElements={nodes.length > 200 && !large}
                  minZoom={0.02}
                  // A large graph opens at its first block, at full size: fitting it all would
                  // draw every block at once.
                  fitView={drawn.nodes.length <= LARGE}
                  defaultViewport={large ? start : undefined}
                  deleteKeyCode={["Delete", "Backspace"]}
                >
                  <Background />
                  <Controls />
                  {nodes.length <= 2000 && <MiniMap pannable zoomable />}
                </ReactFlow>
              ) : graph ? null : (
                <div className="error-text">the file is not a JSON object; fix it in the text below</div>
              )}
            </div>
            {run?.progress && <ProgressBar p={run.progress} onStop={() => api.del(`/api/runs/${run.id}`)} />}
            {runs.length > 0 && (
              <div className="run-tabs">
                {runs.map((r) => (
                  <button key={r.id} className={r.id === current ? "on" : ""} onClick={() => setCurrent(r.id)}>
                    {r.label} {r.summary ? `(${r.summary.status})` : "…"}
                  </button>
                ))}
              </div>
            )}
            {run && <Results runs={runs} current={run} />}
            <details className="source">
              <summary>the file's text</summary>
              <textarea value={text} onChange={(e) => setText(e.target.value)} spellCheck={false} rows={20} />
            </details>
          </section>
          <aside className="side">
            {selected && graph ? (
              <Inspector
                id={selected}
                graph={graph}
                type={types.get(graph.blocks?.[selected]?.type ?? "")}
                schema={schema}
                error={error}
                onParam={(n, v) => edit((t) => setAt(t, ["blocks", selected, "params", n], v))}
              />
            ) : (
              <div className="muted">
                Click a block to see its parameters and docs. Drag a type from the palette (or
                double-click it) to add a block, drag from an output to an input to connect, select
                and press Delete to remove.
              </div>
            )}
          </aside>
        </div>
      )}
    </div>
  );
}

createRoot(document.getElementById("root")!).render(
  <ReactFlowProvider>
    <Workbench />
  </ReactFlowProvider>,
);
