// Open a sigmascope HTML report in headless Chromium as a user would, offline.
//
//   node tests/browser/check_report.mjs REPORT.html OUT_DIR
//
// Waits until every plotly figure has drawn, saves a screenshot of the page and one of each
// figure (OUT_DIR/page.png, OUT_DIR/<figure id>.png), and prints one JSON line: the figure ids,
// every request the page made, console errors and page errors. The browser: chromium.mjs.
import { join, resolve } from "node:path";
import { pathToFileURL } from "node:url";

import { launch } from "./chromium.mjs";

const [report, outDir] = process.argv.slice(2);
if (!report || !outDir) {
  console.error("usage: node check_report.mjs REPORT.html OUT_DIR");
  process.exit(2);
}
const { browser, close } = await launch({ width: 1200, height: 900 }, ["--disable-gpu"]);
const result = { requests: [], consoleErrors: [], pageErrors: [], figures: [] };
try {
  const page = browser.pages()[0] || (await browser.newPage());
  page.on("request", (request) => result.requests.push(request.url()));
  page.on("console", (message) => { if (message.type() === "error") result.consoleErrors.push(message.text()); });
  page.on("pageerror", (error) => result.pageErrors.push(String(error)));
  const url = pathToFileURL(resolve(report)).href;
  result.url = url;
  await page.goto(url, { waitUntil: "load", timeout: 60000 });
  // plotly adds .main-svg to a figure's div once it has drawn it.
  await page.waitForFunction(() => {
    const divs = [...document.querySelectorAll("div.plotly-graph-div")];
    return divs.length > 0 && divs.every((d) => d.querySelector(".main-svg"));
  }, null, { polling: 250, timeout: Number(process.env.FIGURE_TIMEOUT_MS || 60000) });
  await page.waitForTimeout(500);
  result.figures = await page.$$eval("div.plotly-graph-div", (divs) => divs.map((d) => d.id));
  result.summary = await page.$eval("pre.summary", (e) => e.textContent);
  await page.screenshot({ path: join(outDir, "page.png"), fullPage: true });
  for (const id of result.figures) {
    const figure = await page.$(`[id="${id}"]`);
    await figure.scrollIntoViewIfNeeded();
    await figure.screenshot({ path: join(outDir, `${id}.png`) });
  }
} catch (error) {
  result.error = String(error);
  try {
    result.undrawn = await browser.pages()[0].$$eval("div.plotly-graph-div",
      (divs) => divs.filter((d) => !d.querySelector(".main-svg")).map((d) => d.id));
  } catch {}
} finally {
  await close();
}
console.log(JSON.stringify(result));
process.exit(result.error ? 1 : 0);
