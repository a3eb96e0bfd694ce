// The Timings panel: the result's `stages` (pipeline order, each with its substages) as one
// stacked bar, each stage's width its share of the run, and a table with the substages nested
// under their stage. Stage names come from uavloc; text only reaches the page through textContent.
const SVG = "http://www.w3.org/2000/svg";
const COLOURS = ["#1d3557", "#457b9d", "#a8dadc", "#2a9d8f", "#e9c46a", "#f4a261", "#e76f51", "#8d5a97"];

// Draws `stages` ([{stage, ms, parts: [{name, ms}]}]) into the bar `svg` and the table `table`.
export function showTimings(svg, table, stages) {
  const total = stages.reduce((s, t) => s + t.ms, 0);
  const share = (ms) => (total > 0 ? ms / total : 0);
  svg.replaceChildren();
  svg.setAttribute("viewBox", "0 0 100 6");
  svg.setAttribute("preserveAspectRatio", "none");
  let x = 0;
  stages.forEach((s, i) => {
    const r = document.createElementNS(SVG, "rect");
    const w = 100 * share(s.ms);
    Object.entries({ x, y: 0, width: w, height: 6, fill: COLOURS[i % COLOURS.length] })
      .forEach(([k, v]) => r.setAttribute(k, v));
    r.setAttribute("class", "stage");
    r.dataset.stage = s.stage;
    const title = document.createElementNS(SVG, "title");
    title.textContent = `${s.stage}: ${s.ms.toFixed(0)} ms (${(100 * share(s.ms)).toFixed(0)} %)`;
    r.append(title);
    svg.append(r);
    x += w;
  });
  table.replaceChildren();
  const row = (name, ms, cls, colour) => {
    const tr = document.createElement("tr");
    tr.className = cls;
    const th = document.createElement("th");
    if (colour) {
      const key = document.createElement("span");
      key.className = "key";
      key.style.background = colour;
      th.append(key);
    }
    th.append(name);
    const td = document.createElement("td");
    td.textContent = `${ms.toFixed(0)} ms`;
    const pc = document.createElement("td");
    pc.textContent = `${(100 * share(ms)).toFixed(0)} %`;
    tr.append(th, td, pc);
    table.append(tr);
  };
  stages.forEach((s, i) => {
    row(s.stage, s.ms, "stage", COLOURS[i % COLOURS.length]);
    for (const p of s.parts) row(p.name, p.ms, "part");
  });
  row("total", total, "total");
}
