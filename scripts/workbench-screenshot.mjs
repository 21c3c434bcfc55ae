#!/usr/bin/env node
// The README's picture of the workbench (docs/figures/workbench.png), taken by headless Chromium
// from a real `blockflow serve`: the paper's graph run twice (the second with a Delta that is not
// the delay), the two runs' estimates of v' overlaid, the metrics table.
//   scripts/workbench-screenshot.mjs [BUILD_DIR] [OUT.png]
import { spawn } from "node:child_process";
import { cpSync, mkdtempSync, rmSync } from "node:fs";
import { createRequire } from "node:module";
import { tmpdir } from "node:os";
import { dirname, join, resolve } from "node:path";
import { fileURLToPath } from "node:url";

const src = resolve(dirname(fileURLToPath(import.meta.url)), "..");
const build = resolve(process.argv[2] ?? join(src, "build"));
const out = resolve(process.argv[3] ?? join(src, "docs/figures/workbench.png"));
const { chromium } = createRequire(join(build, "web/node_modules/"))("playwright-core");

const root = mkdtempSync(join(tmpdir(), "blockflow-shot-"));
cpSync(join(src, "graphs"), join(root, "graphs"), { recursive: true });
const server = spawn(join(build, "bin/blockflow"), ["serve", "--root", root], {
  stdio: ["ignore", "pipe", "inherit"],
});
const url = await new Promise((ok) => {
  let text = "";
  server.stdout.on("data", (d) => {
    text += d;
    if (text.includes("\n")) ok(text.slice(0, text.indexOf("\n")));
  });
});
const browser = await chromium.launch({ executablePath: "/usr/bin/chromium", args: ["--no-sandbox"] });
try {
  const page = await browser.newPage({ viewport: { width: 1500, height: 1250 } });
  await page.goto(`${url}&graph=graphs/paper/two_step_fig4-6.json`);
  const ok = page.locator('.verdict[data-ok="true"]');
  await ok.waitFor();
  await page.locator("button.run").click();
  await page.locator(".summary", { hasText: "completed" }).waitFor();
  await page.locator('[data-block="diff"]').click();
  const delta = page.locator('.param[data-param="delta"] input');
  await delta.fill("0.4");
  await delta.press("Enter");
  await ok.waitFor();
  await page.locator("button.run").click();
  await page.locator(".run-tabs button", { hasText: "run 2" }).filter({ hasText: "completed" }).waitFor();
  await page.locator(".summary select").selectOption("1");
  // diff.stage2[1], the estimate of v', in both runs.
  for (const box of await page.locator(".plot .columns input").all()) {
    const name = await box.evaluate((e) => e.parentElement.textContent);
    if ((name === "diff.stage2[1]") !== (await box.isChecked())) await box.click();
  }
  await page.waitForFunction(() =>
    [...document.querySelectorAll(".plot .u-legend .u-label")].some((l) => l.textContent.includes("(run 1")),
  );
  await page.screenshot({ path: out });
  console.log(`wrote ${out}`);
} finally {
  await browser.close();
  server.kill("SIGINT");
  await new Promise((r) => server.on("exit", r));
  rmSync(root, { recursive: true, force: true });
}
