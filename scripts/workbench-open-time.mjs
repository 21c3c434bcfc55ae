#!/usr/bin/env node
// How long the workbench page takes to be interactive on a graph: `blockflow serve` on the
// source tree, headless Chromium (Debian's, through the build tree's playwright-core), the page
// opened with ?graph=FILE ROUNDS times in one browser (the first visit is cold, the later ones
// have the bundle in the cache), timed from navigation to the engine's verdict shown and every
// block drawn.
//
//   node scripts/workbench-open-time.mjs [BUILD_DIR] [GRAPH] [ROUNDS]
//     (defaults: build, graphs/paper/two_step_fig4-6.json, 5)
import { spawn } from "node:child_process";
import { createRequire } from "node:module";
import { dirname, join, resolve } from "node:path";
import { fileURLToPath } from "node:url";

const src = resolve(dirname(fileURLToPath(import.meta.url)), "..");
const build = resolve(process.argv[2] ?? join(src, "build"));
const graph = process.argv[3] ?? "graphs/paper/two_step_fig4-6.json";
const rounds = Number(process.argv[4] ?? 5);
const { chromium } = createRequire(join(build, "web/node_modules/"))("playwright-core");

const server = spawn(join(build, "bin/blockflow"), ["serve", "--port", "0", "--root", src], {
  stdio: ["ignore", "pipe", "inherit"],
});
const url = await new Promise((done) => {
  let text = "";
  server.stdout.on("data", (d) => {
    text += d;
    if (text.includes("\n")) done(text.split("\n")[0]);
  });
});
const browser = await chromium.launch({ executablePath: "/usr/bin/chromium", args: ["--no-sandbox"] });
try {
  const page = await browser.newPage({ viewport: { width: 1500, height: 950 } });
  const blocks = Object.keys(JSON.parse((await import("node:fs")).readFileSync(join(src, graph))).blocks).length;
  for (let i = 0; i < rounds; ++i) {
    const t0 = Date.now();
    await page.goto(`${url}&graph=${encodeURIComponent(graph)}`);
    await page.locator(".verdict[data-ok]").waitFor();
    await page.locator(".react-flow__node").nth(blocks - 1).waitFor();
    console.log(`${graph}: interactive after ${Date.now() - t0} ms${i === 0 ? " (cold)" : ""}`);
  }
} finally {
  await browser.close();
  server.kill("SIGINT");
}
