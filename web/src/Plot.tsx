// A sink's signals as an interactive uPlot chart: drag to zoom (the server sends the window again,
// decimated to the chart's width in pixels: min/max per pixel column), double-click to zoom out,
// columns picked by check boxes, and a second run's columns overlaid (dashed).
import { useEffect, useRef, useState } from "react";
import uPlot from "uplot";
import { api, type Columns } from "./api";

const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2"];

export interface PlotSource {
  run: string;
  label: string;
  columns: string[]; // what the run's sink records
}

interface Props {
  sink: string;
  columns: string[]; // without "t"
  runs: PlotSource[]; // the first is the run shown, the others overlaid
}

async function fetchColumns(run: string, sink: string, cols: string[], points: number,
                            window: [number, number] | null): Promise<Columns> {
  const q = new URLSearchParams({ points: String(points), columns: cols.join(",") });
  if (window) {
    q.set("from", String(window[0]));
    q.set("to", String(window[1]));
  }
  return api.get<Columns>(`/api/runs/${run}/sinks/${encodeURIComponent(sink)}?${q}`);
}

export function Plot({ sink, columns, runs }: Props) {
  const box = useRef<HTMLDivElement>(null);
  const chart = useRef<uPlot | null>(null);
  const [picked, setPicked] = useState<string[]>(columns.slice(0, 6));
  const [window, setWindow] = useState<[number, number] | null>(null);
  const [info, setInfo] = useState("");

  useEffect(() => setPicked(columns.slice(0, 6)), [columns.join(",")]);

  useEffect(() => {
    let cancelled = false;
    const el = box.current;
    if (!el || picked.length === 0) return;
    const width = Math.max(300, el.clientWidth - 10);
    // Another run's sink shows the picked columns it records.
    const shown = runs
      .map((r) => ({ ...r, cols: picked.filter((c) => r.columns.includes(c)) }))
      .filter((r, i) => i === 0 || r.cols.length > 0);
    Promise.all(shown.map((r) => fetchColumns(r.run, sink, r.cols, width, window)))
      .then((all) => {
        if (cancelled) return;
        const tables = all.map((c) => c.data as uPlot.AlignedData);
        const data = tables.length === 1 ? tables[0] : uPlot.join(tables);
        const series: uPlot.Series[] = [{ label: "t" }];
        all.forEach((c, r) =>
          c.columns.slice(1).forEach((name) =>
            series.push({
              label: shown.length > 1 ? `${name} (${shown[r].label})` : name,
              stroke: COLORS[(series.length - 1) % COLORS.length],
              dash: r > 0 ? [6, 4] : undefined,
              width: 1.2,
              spanGaps: true,
            }),
          ),
        );
        setInfo(
          all
            .map((c, r) => `${shown[r].label}: ${c.rows} rows${c.decimated ? ", decimated" : ""}`)
            .join("; "),
        );
        chart.current?.destroy();
        const opts: uPlot.Options = {
          width,
          height: 260,
          series,
          scales: { x: { time: false } },
          axes: [{ label: "t (s)" }, {}],
          cursor: { drag: { x: true, y: false } },
          hooks: {
            setSelect: [
              (u) => {
                if (u.select.width < 3) return;
                const lo = u.posToVal(u.select.left, "x");
                const hi = u.posToVal(u.select.left + u.select.width, "x");
                u.setSelect({ left: 0, top: 0, width: 0, height: 0 }, false);
                setWindow([lo, hi]);
              },
            ],
          },
        };
        chart.current = new uPlot(opts, data, el);
        chart.current.over.ondblclick = () => setWindow(null);
      })
      .catch((e) => !cancelled && setInfo(String(e.message ?? e)));
    return () => {
      cancelled = true;
    };
  }, [sink, picked.join(","), runs.map((r) => r.run).join(","), window]);

  useEffect(() => () => chart.current?.destroy(), []);

  return (
    <div className="plot" data-sink={sink}>
      <div className="plot-head">
        <b>{sink}</b> <span className="muted">{info}</span>
        {window && (
          <button onClick={() => setWindow(null)} title="show the whole run">
            zoom out
          </button>
        )}
      </div>
      <div className="columns">
        {columns.map((c) => (
          <label key={c}>
            <input
              type="checkbox"
              checked={picked.includes(c)}
              onChange={(e) =>
                setPicked(e.target.checked ? [...picked, c] : picked.filter((p) => p !== c))
              }
            />
            {c}
          </label>
        ))}
      </div>
      <div ref={box} className="chart" />
    </div>
  );
}

/// A study's summary: one metric's means against one key, a line per value of another key,
/// each mean with its 95% interval (dashed).
export function StudyPlot({ points, metric, x, series }: {
  points: any[];
  metric: string;
  x: string;
  series: string;
}) {
  const box = useRef<HTMLDivElement>(null);
  useEffect(() => {
    const el = box.current;
    if (!el || !metric || !x) return;
    const groups = new Map<string, any[]>();
    for (const p of points) {
      const key = series ? JSON.stringify(p.keys[series]) : "";
      if (!groups.has(key)) groups.set(key, []);
      groups.get(key)!.push(p);
    }
    const tables: uPlot.AlignedData[] = [];
    const uSeries: uPlot.Series[] = [{ label: x }];
    let k = 0;
    for (const [key, ps] of groups) {
      ps.sort((a, b) => a.keys[x] - b.keys[x]);
      const xs = ps.map((p) => Number(p.keys[x]));
      const m = ps.map((p) => p.metrics[metric]?.mean ?? null);
      const lo = ps.map((p) => p.metrics[metric]?.ci95_low ?? null);
      const hi = ps.map((p) => p.metrics[metric]?.ci95_high ?? null);
      tables.push([xs, m, lo, hi] as uPlot.AlignedData);
      const color = COLORS[k++ % COLORS.length];
      const name = series ? `${series} = ${key}` : metric;
      uSeries.push({ label: `${name} mean`, stroke: color, width: 1.5, points: { show: true } });
      uSeries.push({ label: "95% low", stroke: color, dash: [4, 4], width: 1 });
      uSeries.push({ label: "95% high", stroke: color, dash: [4, 4], width: 1 });
    }
    if (tables.length === 0) return;
    const data = tables.length === 1 ? tables[0] : uPlot.join(tables);
    const u = new uPlot(
      {
        width: Math.max(300, el.clientWidth - 10),
        height: 280,
        series: uSeries,
        scales: { x: { time: false } },
        axes: [{ label: x }, { label: metric }],
      },
      data,
      el,
    );
    return () => u.destroy();
  }, [points, metric, x, series]);
  return <div ref={box} className="chart" />;
}
