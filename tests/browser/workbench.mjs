// The workbench page in a real headless Chromium (playwright-core over /usr/bin/chromium),
// against a real `blockflow serve`: open a graph, see it drawn, edit a parameter (a bad value is
// shown on its block and field with the CLI's words), save (only the edited value changes in the
// file), add, connect and delete blocks, run with progress and a stop button (the run held by the
// "hold" fixture, never timed), see the plots and metrics, run a study and sort its runs, open a
// 10 000-block graph. Every wait is for an event on the page; the long timeouts are safety nets.
// The times it measures are printed, never compared.
//
//   node tests/browser/workbench.mjs [SCREENSHOT_DIR]
// Environment: BLOCKFLOW_EXE, BLOCKFLOW_SOURCE_DIR, BLOCKFLOW_WEB_MODULES (node_modules with
// playwright-core), BLOCKFLOW_WEB_DIR (the bundle), BLOCKFLOW_FIXTURE_PLUGIN_DIR, CHROMIUM.
// Exit status 77 (skipped) when Chromium, playwright-core or the bundle is missing.
import assert from "node:assert/strict";
import { spawn } from "node:child_process";
import { cpSync, existsSync, mkdtempSync, readFileSync, rmSync, writeFileSync } from "node:fs";
import { createRequire } from "node:module";
import { tmpdir } from "node:os";
import { join } from "node:path";

const SKIP = 77;
const env = process.env;
const chromiumPath = env.CHROMIUM ?? "/usr/bin/chromium";
const skip = (why) => {
  console.log(`SKIPPED: ${why}`);
  process.exit(SKIP);
};
if (!existsSync(chromiumPath)) skip(`no Chromium at ${chromiumPath} (scripts/setup-deps installs it)`);
if (!env.BLOCKFLOW_WEB_DIR || !existsSync(join(env.BLOCKFLOW_WEB_DIR, "index.html")))
  skip("the workbench page was not built (npm missing at build time)");
let chromium;
try {
  ({ chromium } = createRequire(join(env.BLOCKFLOW_WEB_MODULES, "/"))("playwright-core"));
} catch (e) {
  skip(`playwright-core is not in ${env.BLOCKFLOW_WEB_MODULES}: ${e.message}`);
}

/// Resolves once the diagram's view has stayed put for three frames (after a zoom or a fit).
const settled = (page) =>
  page.evaluate(
    () =>
      new Promise((resolve) => {
        let last = "", same = 0;
        const look = () => {
          const t = document.querySelector(".react-flow__viewport")?.style.transform ?? "";
          same = t === last ? same + 1 : 0;
          last = t;
          if (same >= 3) resolve();
          else requestAnimationFrame(look);
        };
        requestAnimationFrame(look);
      }),
  );

const SAFETY = 5 * 60 * 1000; // a broken test fails after this; no test measures it
const shots = process.argv[2];
const root = mkdtempSync(join(tmpdir(), "blockflow-browser-"));
const src = env.BLOCKFLOW_SOURCE_DIR;
cpSync(join(src, "graphs"), join(root, "graphs"), { recursive: true });
const sine = readFileSync(join(src, "graphs/examples/delayed_sine.json"), "utf8");
writeFileSync(join(root, "sine.json"), sine);

// The paper graph held at t = 1 by the hold fixture until the file `release` exists.
const hold = { signal: join(root, "holding"), release: join(root, "release") };
const held = JSON.parse(readFileSync(join(src, "graphs/paper/two_step_fig4-6.json"), "utf8"));
held.blocks.hold = { type: "hold", params: { at: 1, ...hold } };
held.connections.push({ from: "source.y", to: "hold.u" });
writeFileSync(join(root, "held.json"), JSON.stringify(held, null, 2));

// 10 000 blocks: a source and a chain of gains into a sink.
const big = { format: "blockflow-graph/1", simulation: { t_end: 0.01, dt: 0.001 }, blocks: {}, connections: [] };
big.blocks.s = { type: "sine" };
let last = "s.y";
for (let i = 0; i < 9998; ++i) {
  big.blocks[`g${i}`] = { type: "gain", params: { k: 1 } };
  big.connections.push({ from: last, to: `g${i}.u` });
  last = `g${i}.y`;
}
big.blocks.sink = { type: "memory_sink" };
big.connections.push({ from: last, to: "sink.u" });
writeFileSync(join(root, "big.json"), JSON.stringify(big, null, 1));

const server = spawn(
  env.BLOCKFLOW_EXE,
  ["serve", "--port", "0", "--root", root, "--plugin-path", env.BLOCKFLOW_FIXTURE_PLUGIN_DIR],
  { stdio: ["ignore", "pipe", "inherit"] },
);
const url = await new Promise((resolve, reject) => {
  let out = "";
  server.stdout.on("data", (d) => {
    out += d;
    if (out.includes("\n")) resolve(out.slice(0, out.indexOf("\n")));
  });
  server.on("exit", (code) => reject(new Error(`blockflow serve ended (${code}) before its URL`)));
});
console.log(`serving ${url}`);

const browser = await chromium.launch({ executablePath: chromiumPath, args: ["--no-sandbox"] });
let failed = false;
let page;
try {
  page = await browser.newPage({ viewport: { width: 1500, height: 950 } });
  page.setDefaultTimeout(env.BLOCKFLOW_BROWSER_TIMEOUT ? Number(env.BLOCKFLOW_BROWSER_TIMEOUT) : SAFETY);
  page.on("pageerror", (e) => {
    console.log(`page error: ${e.message}`);
    failed = true;
  });
  const verdict = page.locator(".verdict");
  const okVerdict = page.locator('.verdict[data-ok="true"]');
  const badVerdict = page.locator('.verdict[data-ok="false"]');

  // Opened with a graph: drawn, checked.
  let t0 = Date.now();
  await page.goto(`${url}&graph=sine.json`);
  await okVerdict.waitFor();
  await page.locator(".react-flow__node").nth(2).waitFor();
  console.log(`sine.json interactive after ${Date.now() - t0} ms`);
  assert.equal(await page.locator(".react-flow__node").count(), 3);
  assert.match(await verdict.innerText(), /sine\.json: ok \(3 blocks, 0 states, 20000 steps of rk4\)/);
  // Ports and the palette (plugins among them, with their docs).
  assert.equal(await page.locator('[data-block="delay"] .port.in').count(), 1);
  assert.ok((await page.locator(".palette .type").count()) > 20);
  assert.ok((await page.locator(".palette .plugin").count()) > 0, "plugin types in the palette");

  // A bad parameter: the CLI's message, on the block and on the field.
  await page.locator('[data-block="delay"]').click();
  const field = page.locator('.param[data-param="delay"] input');
  // The fields are typed by the block type's declaration: a number > 0, a choice.
  assert.equal(await field.getAttribute("type"), "number");
  assert.equal(await field.getAttribute("min"), "0");
  const choice = page.locator('.param[data-param="interpolation"] select option');
  assert.deepEqual(await choice.allInnerTexts(), ["cubic", "linear"]);
  assert.match(await page.locator('.param[data-param="delay"] .doc').innerText(), /number > 0/);
  await field.fill("-1");
  await field.press("Enter");
  await badVerdict.waitFor();
  assert.match(await verdict.innerText(), /sine\.json: \/blocks\/delay\/params\/delay: /);
  await page.locator('[data-block="delay"].bad').waitFor();
  await page.locator('.param.bad[data-param="delay"]').waitFor();
  await field.fill("0.3");
  await field.press("Enter");
  await okVerdict.waitFor();
  // Saved: the file differs from the original in that value alone.
  await page.getByRole("button", { name: "save", exact: true }).click();
  await page.locator(".message", { hasText: "saved sine.json" }).waitFor();
  assert.equal(readFileSync(join(root, "sine.json"), "utf8"), sine.replace('"delay": 0.5', '"delay": 0.3'));

  // Add a block from the palette, connect it by dragging, delete it.
  await page.locator('.palette .type[data-type="gain"]').dblclick();
  await page.locator('[data-block="gain1"]').waitFor();
  // The engine's verdict on the new block has arrived (so nothing redraws during the drag).
  await page.locator('.verdict[data-ok="false"]', { hasText: "'gain1.u' has no driver" }).waitFor();
  await page.getByRole("button", { name: "fit view" }).click();
  await settled(page);
  const from = await page.locator('[data-block="source"] .port.out .react-flow__handle').first().boundingBox();
  const to = await page.locator('[data-block="gain1"] .port.in .react-flow__handle').first().boundingBox();
  await page.mouse.move(from.x + from.width / 2, from.y + from.height / 2);
  await page.mouse.down();
  await page.mouse.move(to.x + to.width / 2, to.y + to.height / 2, { steps: 10 });
  await page.mouse.up();
  await page.waitForFunction(() => document.querySelectorAll(".react-flow__edge").length === 4);
  await okVerdict.waitFor();
  await page.locator('[data-block="gain1"]').click();
  await page.keyboard.press("Delete");
  await page.waitForFunction(() => !document.querySelector('[data-block="gain1"]'));
  await page.waitForFunction(() => document.querySelectorAll(".react-flow__edge").length === 3);
  // Added, connected and removed again: the text is the saved file's, byte for byte.
  await page.waitForFunction(() => document.querySelector(".path")?.textContent === "sine.json");

  // A block moved: its position goes into the file's "layout", the rest stays as it was.
  const delay = await page.locator('[data-block="delay"] .block-title').boundingBox();
  await page.mouse.move(delay.x + 20, delay.y + 8);
  await page.mouse.down();
  await page.mouse.move(delay.x + 20, delay.y + 80, { steps: 8 });
  await page.mouse.up();
  await page.waitForFunction(() => document.querySelector(".path")?.textContent === "sine.json *");
  await page.getByRole("button", { name: "save", exact: true }).click();
  await page.waitForFunction(() => document.querySelector(".path")?.textContent === "sine.json");
  const moved = readFileSync(join(root, "sine.json"), "utf8");
  const edited = sine.replace('"delay": 0.5', '"delay": 0.3');
  const xy = /"layout": \{"delay": \[(-?\d+), (-?\d+)\]\}/.exec(moved);
  assert.ok(xy, moved);
  assert.equal(moved, edited.replace(/\]\n\}\n$/, `],\n  "layout": {"delay": [${xy[1]}, ${xy[2]}]}\n}\n`));

  // Run it: the plots of its sink.
  await okVerdict.waitFor();
  await page.locator("button.run").click();
  await page.locator('.plot[data-sink="sink"] canvas').waitFor();
  await page.locator(".summary", { hasText: "completed" }).waitFor();
  // The solver's accuracy figures, as the CLI's accuracy: line gives them (this graph has no
  // states: no error to estimate).
  assert.equal(await page.locator(".results .accuracy").innerText(), "accuracy: rk4: 20000 steps, 0 evaluations");
  const plotInfo = page.locator('.plot[data-sink="sink"] .plot-head .muted');
  await page.waitForFunction(() =>
    document.querySelector('.plot[data-sink="sink"] .plot-head .muted')?.textContent.includes("2001 rows"),
  );
  // Zoomed by dragging across the plot: the server sends that window's rows again.
  const over = await page.locator('.plot[data-sink="sink"] .u-over').boundingBox();
  await page.mouse.move(over.x + over.width * 0.2, over.y + over.height / 2);
  await page.mouse.down();
  await page.mouse.move(over.x + over.width * 0.4, over.y + over.height / 2, { steps: 5 });
  await page.mouse.up();
  const wholeRun = page.locator(".plot-head button", { hasText: "zoom out" });
  await wholeRun.waitFor();
  await page.waitForFunction(() => {
    const t = document.querySelector('.plot[data-sink="sink"] .plot-head .muted')?.textContent ?? "";
    return /: \d+ rows/.test(t) && !t.includes("2001 rows");
  });
  const zoomed = Number(/: (\d+) rows/.exec(await plotInfo.innerText())[1]);
  assert.ok(zoomed > 0 && zoomed < 2001, `${zoomed} rows in the window`);
  await wholeRun.click();
  await page.waitForFunction(() =>
    document.querySelector('.plot[data-sink="sink"] .plot-head .muted')?.textContent.includes("2001 rows"),
  );
  if (shots) await page.screenshot({ path: join(shots, "workbench_run.png") });

  // The paper graph, held at t = 1: progress, then the stop button.
  await page.getByRole("button", { name: "open…" }).click();
  await page.locator(".files a", { hasText: "held.json" }).click();
  await okVerdict.waitFor();
  await page.locator("button.run").click();
  while (!existsSync(hold.signal)) await page.waitForTimeout(5);
  await page.locator(".progress").waitFor();
  // Released once the server has taken the stop (its answer to the page's DELETE), so that the
  // run stops at the step it holds at.
  const stopped = page.waitForResponse((r) => r.request().method() === "DELETE");
  await page.locator("button.stop").click();
  assert.equal((await stopped).status(), 202);
  writeFileSync(hold.release, "");
  await page.locator(".summary", { hasText: "interrupted" }).waitFor();
  rmSync(hold.release);
  rmSync(hold.signal);

  // Run it to the end (the hold lets it through once released): metrics, and two runs compared.
  writeFileSync(hold.release, "");
  await page.locator("button.run").click();
  await page.locator(".summary", { hasText: "completed" }).waitFor();
  await page.locator("table.metrics td").first().waitFor();
  await page.locator(".summary select").selectOption("2"); // the stopped run: its rows so far
  await page.waitForFunction(() =>
    [...document.querySelectorAll(".plot .u-legend .u-label")].some((l) => l.textContent.includes("(run 2")),
  );
  if (shots) await page.screenshot({ path: join(shots, "workbench.png") });

  // A study: progress, its summary plot and its runs table, sorted by a click.
  await page.getByRole("button", { name: "studies" }).click();
  await page.locator(".studies input").first().fill("graphs/studies/noise_vs_gain.json");
  await page.getByRole("button", { name: "run study" }).click();
  await page.locator("table.runs tbody tr").nth(71).waitFor();
  assert.equal(await page.locator("table.runs tbody tr").count(), 72);
  await page.locator(".studies .chart canvas").waitFor();
  await page.locator("table.runs th").first().click();
  await page.locator("table.runs th", { hasText: "▼" }).waitFor();
  assert.equal(await page.locator("table.runs tbody tr td").first().innerText(), "71");
  if (shots) await page.screenshot({ path: join(shots, "workbench_study.png") });

  // 10 000 blocks: drawn, checked, panned.
  await page.getByRole("button", { name: "graph" }).click();
  t0 = Date.now();
  await page.goto(`${url}&graph=big.json`);
  await okVerdict.waitFor();
  await page.locator(".react-flow__node").first().waitFor();
  console.log(`big.json (10 000 blocks) interactive after ${Date.now() - t0} ms`);
  const pane = await page.locator(".react-flow__pane").boundingBox();
  await page.mouse.move(pane.x + 200, pane.y + 200);
  await page.mouse.down();
  await page.mouse.move(pane.x + 600, pane.y + 300, { steps: 20 });
  await page.mouse.up();
  await page.locator(".react-flow__node").first().waitFor();
  console.log("1 passed, 0 failed");
} catch (e) {
  console.log(`FAILED: ${e.stack ?? e}`);
  failed = true;
  if (shots && page) await page.screenshot({ path: join(shots, "failure.png") });
} finally {
  await browser.close();
  server.kill("SIGINT");
  await new Promise((r) => server.on("exit", r));
  rmSync(root, { recursive: true, force: true });
}
process.exit(failed ? 1 : 0);
