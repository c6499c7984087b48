// Drives Debian's headless Chromium (playwright-core from npm, executablePath /usr/bin/chromium)
// through the viewer of a finished job:
//   node viewer_browser.mjs URL SCREENSHOT.png
// URL is http://HOST:PORT/viewer/JOB#token=TOKEN. Exits 0 when the page reports ready, the WebGL
// canvas is not blank (at least 2 % of its pixels differ from the background colour, read back
// from the canvas), the depth-only toggle works when the job has that mesh, and the console showed
// no error; prints a JSON summary. PLAYWRIGHT_DIR is the npm prefix holding playwright-core.
import { createRequire } from 'node:module';
import path from 'node:path';

const [url, screenshot] = process.argv.slice(2);
if (!url || !screenshot) {
  console.error('usage: node viewer_browser.mjs URL SCREENSHOT.png');
  process.exit(2);
}
const require = createRequire(path.join(process.env.PLAYWRIGHT_DIR || process.cwd(), 'node_modules', 'x.js'));
const { chromium } = require('playwright-core');

const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  headless: true,
  // No GPU here: WebGL through SwiftShader, Chromium's software renderer.
  args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist'],
});
const errors = [];
let summary = {};
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  page.on('console', (m) => { if (m.type() === 'error') errors.push('console: ' + m.text()); });
  page.on('pageerror', (e) => errors.push('page: ' + e.message));
  page.on('requestfailed', (r) => errors.push('request failed: ' + r.url()));
  await page.goto(url);
  await page.waitForFunction(() => window.viewerState && (window.viewerState.ready || window.viewerState.error),
                             null, { timeout: 180000 });
  const state = await page.evaluate(() => window.viewerState);
  if (state.error) errors.push('viewer: ' + state.error);
  // Fraction of canvas pixels that are not the clear colour (0x20242a).
  const nonBlank = async () => page.evaluate(async () => {
    const canvas = document.querySelector('#view canvas');
    const image = new Image();
    image.src = canvas.toDataURL('image/png');
    await image.decode();
    const c = document.createElement('canvas');
    c.width = image.width; c.height = image.height;
    const g = c.getContext('2d');
    g.drawImage(image, 0, 0);
    const px = g.getImageData(0, 0, c.width, c.height).data;
    let other = 0;
    for (let i = 0; i < px.length; i += 4) {
      if (Math.abs(px[i] - 0x20) + Math.abs(px[i + 1] - 0x24) + Math.abs(px[i + 2] - 0x2a) > 24) other++;
    }
    return other / (px.length / 4);
  });
  summary = { vertices: state.vertices, triangles: state.triangles, non_blank: await nonBlank() };
  await page.screenshot({ path: screenshot });
  if (summary.non_blank < 0.02) errors.push('canvas is blank: ' + summary.non_blank);
  const depthButton = page.locator('#show-depth');
  if (!(await depthButton.isDisabled())) {
    await depthButton.click();
    await page.waitForFunction(() => window.viewerState.mesh === 'depth' || window.viewerState.error,
                               null, { timeout: 120000 });
    summary.depth_only_non_blank = await nonBlank();
    if (summary.depth_only_non_blank < 0.02) errors.push('depth-only canvas is blank');
    await page.locator('#show-enhanced').click();
  }
  summary.report_shown = (await page.locator('#report').textContent()).includes('"frames"');
  if (!summary.report_shown) errors.push('report not shown');
} catch (e) {
  errors.push('driver: ' + e.message);
} finally {
  await browser.close();
}
summary.errors = errors;
console.log(JSON.stringify(summary));
process.exit(errors.length === 0 ? 0 : 1);
