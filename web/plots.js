// Small SVG plots for the dashboard (no library: nothing is fetched from the internet): axis
// titles with units, 1-2-5 ticks (whole numbers where x counts iterations or steps), legends,
// reference lines, and every value on hover (an SVG <title> on each point).
"use strict";

const Plot = (() => {
  const NS = "http://www.w3.org/2000/svg";
  const BASE = { l: 46, r: 8, t: 8, b: 32 };
  let M = BASE;

  function el(name, attrs, parent) {
    const e = document.createElementNS(NS, name);
    for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
    if (parent) parent.appendChild(e);
    return e;
  }

  function ticks(lo, hi, integer, n = 4) {
    const span = hi - lo, raw = span / n, mag = 10 ** Math.floor(Math.log10(raw));
    let step = [1, 2, 5, 10].map((k) => k * mag).find((s) => s >= raw) || raw;
    if (integer) step = Math.max(1, Math.round(step));
    const out = [];
    for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9 * span; v += step) out.push(v);
    return { values: out, step };
  }

  function fmt(v, step) {
    const digits = Math.max(0, -Math.floor(Math.log10(step || 1)));
    return v.toFixed(Math.min(digits, 4));
  }

  function frame(svg, xs, ys, opts) {
    svg.innerHTML = "";
    const W = svg.clientWidth || 300, H = svg.clientHeight || 190;
    svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
    const fin = (a) => a.filter((v) => v !== null && Number.isFinite(v));
    let [x0, x1] = [Math.min(...fin(xs)), Math.max(...fin(xs))];
    let [y0, y1] = [Math.min(...fin(ys)), Math.max(...fin(ys))];
    if (!Number.isFinite(x0)) { x0 = 0; x1 = 1; }
    if (!Number.isFinite(y0)) { y0 = 0; y1 = 1; }
    if (opts.yMin !== undefined) y0 = Math.min(y0, opts.yMin);
    if (x1 === x0) { x0 -= 0.5; x1 += 0.5; }
    if (y1 === y0) { y0 -= 0.5; y1 += 0.5; }
    const pad = (y1 - y0) * 0.08; y0 -= opts.yMin !== undefined && y0 >= opts.yMin ? 0 : pad; y1 += pad;
    const sx = (x) => M.l + ((x - x0) / (x1 - x0)) * (W - M.l - M.r);
    const sy = (y) => H - M.b - ((y - y0) / (y1 - y0)) * (H - M.t - M.b);
    el("line", { x1: M.l, y1: H - M.b, x2: W - M.r, y2: H - M.b, class: "axis" }, svg);
    el("line", { x1: M.l, y1: M.t, x2: M.l, y2: H - M.b, class: "axis" }, svg);
    const ty = ticks(y0, y1, false), tx = ticks(x0, x1, opts.integerX);
    for (const v of ty.values) {
      el("line", { x1: M.l, x2: W - M.r, y1: sy(v), y2: sy(v), class: "grid" }, svg);
      const t = el("text", { x: M.l - 4, y: sy(v) + 3, "text-anchor": "end", class: "tick" }, svg);
      t.textContent = fmt(v, ty.step);
    }
    for (const v of tx.values) {
      const t = el("text", { x: sx(v), y: H - M.b + 12, "text-anchor": "middle", class: "tick" }, svg);
      t.textContent = fmt(v, tx.step);
    }
    if (opts.xlabel) {
      const t = el("text", { x: (M.l + W - M.r) / 2, y: H - 3, "text-anchor": "middle", class: "label" }, svg);
      t.textContent = opts.xlabel;
    }
    if (opts.ylabel) {
      const t = el("text", { x: 10, y: (M.t + H - M.b) / 2, "text-anchor": "middle", class: "label",
        transform: `rotate(-90 10 ${(M.t + H - M.b) / 2})` }, svg);
      t.textContent = opts.ylabel;
    }
    return { sx, sy, W, H, el: (n, a) => el(n, a, svg) };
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

  /** Legend entries laid out in rows above the plot area, wrapping at the plot's width. */
  function layout(items, W) {
    let x = BASE.l, row = 0;
    return items.map((s) => {
      const w = 26 + 5.4 * s.label.length;
      if (x + w > W && x > BASE.l) { x = BASE.l; row += 1; }
      const at = { s, x, y: 4 + 13 * row };
      x += w;
      return at;
    });
  }

  function legend(f, placed) {
    const g = f.el("g", { class: "legend" });
    for (const { s, x, y } of placed) {
      const ref = !Array.isArray(s.x);
      el("line", { x1: x, x2: x + 14, y1: y + 5, y2: y + 5, stroke: s.color || "#555",
        "stroke-width": 2.5, "stroke-dasharray": ref ? "4 3" : "", class: "swatch" }, g);
      const t = el("text", { x: x + 17, y: y + 9, class: "legend-text" }, g);
      t.textContent = s.label;
    }
  }

  /** Lines with optional bands and error bars.
   *  series: [{x, y, lo, hi, err, color, dots, cls, label, unit}]
   *  opts: {xlabel, ylabel, integerX, refs: [{y, label, color}], yMin, hover(i, s)} */
  function draw(svg, series, opts = {}) {
    const refs = opts.refs || [];
    const items = [...series.filter((s) => s.label), ...refs.filter((r) => r.label)];
    const placed = layout(items, svg.clientWidth || 300);
    const rows = placed.length ? 1 + Math.max(...placed.map((p) => (p.y - 4) / 13)) : 0;
    M = { ...BASE, t: BASE.t + 13 * rows };
    const xs = series.flatMap((s) => s.x);
    const ys = series.flatMap((s) => [...s.y, ...(s.lo || []), ...(s.hi || []),
      ...(s.err ? s.y.map((v, i) => v + s.err[i]) : []), ...(s.err ? s.y.map((v, i) => v - s.err[i]) : [])]);
    const f = frame(svg, xs, [...ys, ...refs.map((r) => r.y)], opts);
    for (const r of refs) {
      f.el("line", { x1: M.l, x2: f.W - M.r, y1: f.sy(r.y), y2: f.sy(r.y), stroke: r.color || "#555",
        "stroke-dasharray": "4 3", class: "ref" });
    }
    for (const s of series) {
      if (s.lo && s.hi) {
        const d = path(f, s.x, s.hi) + path(f, [...s.x].reverse(), [...s.lo].reverse()).replace("M", "L") + "Z";
        f.el("path", { d, fill: s.color, "fill-opacity": 0.18, stroke: "none", class: "band" });
      }
      f.el("path", { d: path(f, s.x, s.y), fill: "none", stroke: s.color, "stroke-width": 1.8,
        class: s.cls || "line" });
      s.x.forEach((x, i) => {
        const y = s.y[i];
        if (y === null || !Number.isFinite(y)) return;
        if (s.err && s.err[i] > 0) {
          f.el("line", { x1: f.sx(x), x2: f.sx(x), y1: f.sy(y - s.err[i]), y2: f.sy(y + s.err[i]),
            stroke: s.color, class: "errorbar" });
        }
        const c = f.el("circle", { cx: f.sx(x), cy: f.sy(y), r: s.dots || s.err ? 3 : 5,
          fill: s.color, class: s.dots || s.err ? "point" : "hover", "fill-opacity": s.dots || s.err ? 1 : 0 });
        const t = el("title", {}, c);
        t.textContent = opts.hover ? opts.hover(i, s, x, y) :
          `${s.label ? s.label + ": " : ""}${opts.xlabel || "x"} ${x}, ${y.toPrecision(4)}${s.unit ? " " + s.unit : ""}` +
          (s.lo && s.hi ? ` (${s.lo[i].toPrecision(4)} to ${s.hi[i].toPrecision(4)})` : "") +
          (s.err && s.err[i] > 0 ? ` ± ${s.err[i].toPrecision(3)}` : "");
      });
    }
    legend(f, placed);
  }

  return { draw, ticks };
})();
