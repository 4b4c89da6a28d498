// Open sigmascope's viewer (a viser server on loopback) in headless Chromium as a user would.
//
//   node tests/browser/check_viewer.mjs URL OUT_DIR VALUE
//
// Waits until the page has connected and drawn, saves a screenshot of the page, which the 3-D
// canvas fills (OUT_DIR/before.png), types VALUE into the first slider's number box (the timeline's
// iteration) and presses Enter, waits, and saves OUT_DIR/after.png. Prints one JSON line: the
// requests the page made outside loopback, console errors and page errors. The browser:
// chromium.mjs.
import { join } from "node:path";

import { launch } from "./chromium.mjs";

const [url, outDir, value] = process.argv.slice(2);
if (!url || !outDir || value === undefined) {
  console.error("usage: node check_viewer.mjs URL OUT_DIR VALUE");
  process.exit(2);
}
const { browser, close } = await launch({ width: 1100, height: 800 });
const result = { outside: [], consoleErrors: [], pageErrors: [] };
try {
  const page = browser.pages()[0] || (await browser.newPage());
  page.on("request", (request) => {
    const address = request.url();
    if (!/^(https?|wss?):\/\/127\.0\.0\.1[:/]|^data:|^blob:/.test(address)) result.outside.push(address);
  });
  page.on("console", (message) => { if (message.type() === "error") result.consoleErrors.push(message.text()); });
  page.on("pageerror", (error) => result.pageErrors.push(String(error)));
  await page.goto(url, { waitUntil: "load", timeout: 60000 });
  const canvas = page.locator("canvas").first();
  await canvas.waitFor({ timeout: 60000 });
  await page.waitForTimeout(Number(process.env.DRAW_WAIT_MS || 8000));  // software WebGL: the first frames are slow
  await page.screenshot({ path: join(outDir, "before.png"), timeout: 60000 });
  const box = page.locator('input[inputmode], input[type="number"], input[type="text"]').first();
  await box.fill(String(value));
  await box.press("Enter");
  await page.waitForTimeout(3000);
  await page.screenshot({ path: join(outDir, "after.png"), timeout: 60000 });
  result.inputs = await page.locator("input").count();
} catch (error) {
  result.error = String(error);
} finally {
  await close();
}
console.log(JSON.stringify(result));
