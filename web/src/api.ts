// The workbench's HTTP API (docs/workbench.md). The token comes from the page's URL and goes
// with every request as a bearer token (event streams carry it in their query).
const token = new URLSearchParams(location.search).get("token") ?? "";

export interface GraphError {
  file: string;
  pointer: string;
  message: string;
  line: string;
}

export class ApiError extends Error {
  constructor(
    public status: number,
    public error: GraphError | { message: string },
  ) {
    super("line" in error ? error.line : error.message);
  }
}

async function call<T>(method: string, path: string, body?: unknown, raw = false): Promise<T> {
  const res = await fetch(path, {
    method,
    headers: {
      Authorization: `Bearer ${token}`,
      ...(body !== undefined && !raw ? { "Content-Type": "application/json" } : {}),
    },
    body: body === undefined ? undefined : raw ? (body as string) : JSON.stringify(body),
  });
  const text = await res.text();
  if (!res.ok) {
    let error: GraphError | { message: string } = { message: text || res.statusText };
    try {
      error = JSON.parse(text).error ?? error;
    } catch {
      /* not JSON: the text is the message */
    }
    throw new ApiError(res.status, error);
  }
  return (raw && method === "GET" ? text : JSON.parse(text)) as T;
}

export const api = {
  get: <T>(path: string) => call<T>("GET", path),
  post: <T>(path: string, body: unknown) => call<T>("POST", path, body),
  del: <T>(path: string) => call<T>("DELETE", path),
  text: (path: string) => call<string>("GET", path, undefined, true),
  put: (path: string, text: string) => call<unknown>("PUT", path, text, true),
  events(path: string): EventSource {
    return new EventSource(`${path}?token=${encodeURIComponent(token)}`);
  },
};

export interface PortDoc {
  name: string;
  width: string;
  doc: string;
  feedthrough?: boolean;
}
export interface ParamDoc {
  name: string;
  doc: string;
  default?: unknown;
  optional?: boolean;
  required?: boolean;
}
export interface BlockTypeDoc {
  name: string;
  origin: string;
  doc: string;
  inputs: PortDoc[];
  outputs: PortDoc[];
  params: ParamDoc[];
  variable_ports?: string;
}
export interface Catalogue {
  types: BlockTypeDoc[];
  not_loaded: { file: string; reason: string }[];
}

export interface Verdict {
  ok: boolean;
  line?: string;
  error?: GraphError;
  connections?: { index: number; width: number; feedthrough: boolean }[];
}

export interface SinkInfo {
  id: string;
  type: string;
  columns: string[];
}

export interface RunSummary {
  id: string;
  status: string;
  graph?: string;
  error?: string;
  steps?: number;
  t_final?: number;
  solver?: string;
  out_dir?: string;
  output_files?: string[];
  reports?: Record<string, any>;
  sinks?: SinkInfo[];
  simulation?: { t_start: number; t_end: number; dt: number; steps: number };
  timings?: Record<string, number | null>;
  /// What the solver did and how accurate it says the numbers are (docs/graph-format.md,
  /// "Accuracy").
  accuracy?: Accuracy;
  warnings?: string[];
  progress?: RunProgress;
  [key: string]: unknown;
}

export interface Accuracy {
  solver: string;
  variable_step: boolean;
  steps: number;
  rejected_steps: number;
  evaluations: number;
  jacobians: number;
  error_estimate: number;
  error_kind: string;
  worst_block: string | null;
  worst_state: number | null;
  rtol?: number;
  atol?: number;
  suggested_dt?: number;
}

export interface RunProgress {
  t?: number;
  t_start?: number;
  t_end?: number;
  fraction?: number;
  steps_per_second?: number | null;
  done?: number;
  total?: number;
  failed?: number;
}

export interface Columns {
  columns: string[];
  rows: number;
  decimated: boolean;
  data: number[][];
}
