// Small SVG plots for the dashboard (no library: nothing is fetched from the internet).
"use strict";

const Plot = (() => {
  const NS = "http://www.w3.org/2000/svg";
  const M = { l: 34, r: 6, t: 6, b: 18 };

  function el(name, attrs, parent) {
    const e = document.createElementNS(NS, name);
    for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
    if (parent) parent.appendChild(e);
    return e;
  }

  function frame(svg, xs, ys) {
    svg.innerHTML = "";
    const W = svg.clientWidth || 300, H = svg.clientHeight || 170;
    svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
    const fin = (a) => a.filter((v) => v !== null && Number.isFinite(v));
    let [x0, x1] = [Math.min(...fin(xs)), Math.max(...fin(xs))];
    let [y0, y1] = [Math.min(...fin(ys)), Math.max(...fin(ys))];
    if (!Number.isFinite(x0)) { x0 = 0; x1 = 1; }
    if (!Number.isFinite(y0)) { y0 = 0; y1 = 1; }
    if (x1 === x0) { x0 -= 0.5; x1 += 0.5; }
    if (y1 === y0) { y0 -= 0.5; y1 += 0.5; }
    const pad = (y1 - y0) * 0.08; y0 -= pad; y1 += pad;
    const sx = (x) => M.l + ((x - x0) / (x1 - x0)) * (W - M.l - M.r);
    const sy = (y) => H - M.b - ((y - y0) / (y1 - y0)) * (H - M.t - M.b);
    el("line", { x1: M.l, y1: H - M.b, x2: W - M.r, y2: H - M.b, stroke: "#999" }, svg);
    el("line", { x1: M.l, y1: M.t, x2: M.l, y2: H - M.b, stroke: "#999" }, svg);
    const fmt = (v) => (Math.abs(v) >= 100 ? v.toFixed(0) : Math.abs(v) >= 1 ? v.toFixed(1) : v.toFixed(3));
    for (const v of [y0 + pad, y1 - pad]) {
      const t = el("text", { x: 2, y: sy(v) + 3 }, svg); t.textContent = fmt(v);
    }
    for (const v of [x0, x1]) {
      const t = el("text", { x: sx(v) - 4, y: H - 4 }, svg); t.textContent = fmt(v);
    }
    return { sx, sy, el: (n, a) => el(n, a, svg) };
  }

  function path(f, xs, ys) {
    let d = "", pen = false;
    xs.forEach((x, i) => {
      const y = ys[i];
      if (y === null || !Number.isFinite(y)) { pen = false; return; }
      d += `${pen ? "L" : "M"}${f.sx(x).toFixed(1)},${f.sy(y).toFixed(1)}`;
      pen = true;
    });
    return d;
  }

  /** Lines with optional bands and error bars: series = [{x, y, lo, hi, err, color, dots}] */
  function draw(svg, series) {
    const xs = series.flatMap((s) => s.x);
    const ys = series.flatMap((s) => [...s.y, ...(s.lo || []), ...(s.hi || []),
      ...(s.err ? s.y.map((v, i) => v + s.err[i]) : []), ...(s.err ? s.y.map((v, i) => v - s.err[i]) : [])]);
    const f = frame(svg, xs, ys);
    for (const s of series) {
      if (s.lo && s.hi) {
        const d = path(f, s.x, s.hi) + path(f, [...s.x].reverse(), [...s.lo].reverse()).replace("M", "L") + "Z";
        f.el("path", { d, fill: s.color, "fill-opacity": 0.18, stroke: "none", class: "band" });
      }
      f.el("path", { d: path(f, s.x, s.y), fill: "none", stroke: s.color, "stroke-width": 1.8,
        class: s.cls || "line" });
      if (s.dots || s.err) {
        s.x.forEach((x, i) => {
          if (s.y[i] === null || !Number.isFinite(s.y[i])) return;
          if (s.err && s.err[i] > 0) {
            f.el("line", { x1: f.sx(x), x2: f.sx(x), y1: f.sy(s.y[i] - s.err[i]), y2: f.sy(s.y[i] + s.err[i]),
              stroke: s.color, class: "errorbar" });
          }
          f.el("circle", { cx: f.sx(x), cy: f.sy(s.y[i]), r: 3, fill: s.color, class: "point" });
        });
      }
    }
  }

  return { draw };
})();
