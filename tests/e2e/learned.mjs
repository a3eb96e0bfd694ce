// The learned matcher in the app: the demo with XFeat's features computed in the pool's two
// workers (the `xfeat` stage), on the device `auto` picks, which on this software adapter
// (SwiftShader) is the CPU; the page must say where XFeat ran, and place the clip.
export async function learnedRun(page, { runEnd, fail }) {
  await page.selectOption("#matcher", "learned");
  await page.selectOption("#xfeat-device", "auto");
  await page.selectOption("#workers", "2");
  const t0 = Date.now();
  await page.click("#demo");
  await runEnd(page);
  const wall = (Date.now() - t0) / 1000;
  const stage = await page.textContent("#stage");
  const infos = await page.$$eval("#messages li.info", (l) => l.map((m) => m.textContent));
  const ran = infos.filter((t) => t.startsWith("XFeat ran on"));
  const gpe = await page.$$eval("#metrics tr", (l) => l.map((r) => r.textContent).find((t) => t.startsWith("position error median")) ?? "");
  const note = await page.textContent("#timings-note");
  console.log(`e2e: learned matcher, 2 workers: "${stage}" after ${wall.toFixed(1)} s; ${gpe}; ${ran.join(" | ")}; "${note}"`);
  if (!stage.startsWith("finished")) fail(`the learned run did not finish: ${stage}`);
  if (ran.length !== 1 || !ran[0].includes("the WebGPU adapter is a software one")) fail(`expected one note that XFeat ran on the CPU for a software adapter, found ${ran.join(" | ") || "none"}`);
  const metres = Number(gpe.match(/([\d.]+) m/)?.[1]);
  if (!(metres < 5)) fail(`the learned run placed the demo ${gpe || "nowhere"}`);
  await page.selectOption("#matcher", "correlation");
  await page.selectOption("#workers", "auto");
}
