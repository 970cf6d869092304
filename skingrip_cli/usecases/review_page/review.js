// skingrip review page: correct cream masks on a canvas. Plain JS, nothing from the network.
// Each image's mask is a Uint8Array (1 = cream) at the image's own resolution; the canvas shows
// the image with the mask overlaid; Save posts the mask as a 0/255 PNG. Beside them: the view's
// reference (the bare limb, an <img>, no mask). A view's region of interest (r) is a rectangle
// dragged on its before or after image, posted to the study's cameras.
"use strict";

const TOKEN = document.body.dataset.token;
const OVERLAY = [0, 170, 255, 115]; // rgba of cream on the overlay
const ROI_COLOR = "#ff8c1a";        // the stored region of interest (as .roi-outline in review.css)
const ROI_DRAFT = "#ffd400";        // the one being drawn
const UNDO_LIMIT = 40;

function api(path) {
  return path + (path.includes("?") ? "&" : "?") + "token=" + encodeURIComponent(TOKEN);
}

const ui = {
  tool: "brush",
  size: 12,            // brush radius, image pixels
  pairs: [],
  index: 0,
  editors: new Map(),  // image id -> Editor (kept across pairs: unsaved edits survive navigation)
  active: null,        // the editor the pointer last used
  showMask: true,      // o toggles the overlay (to see the cream under it)
  undo: [],            // [{editor, mask}] across the page
  saving: false,
  cameras: {},         // view -> {width, height, roi: [x, y, w, h] | null}: the cameras set in the study
  roi: null,           // while r draws: {view, editor, start, rect: [x, y, w, h] | null, dragging}
  roiSaving: false,
};

const $ = (id) => document.getElementById(id);

function setStatus(text, error) {
  const s = $("status");
  s.textContent = text;
  s.classList.toggle("error", !!error);
}

function loadImage(url) {
  return new Promise((resolve, reject) => {
    const im = new Image();
    im.onload = () => resolve(im);
    im.onerror = () => reject(new Error("could not load " + url.split("?")[0]));
    im.src = url;
  });
}

class Editor {
  constructor(doc) {
    this.doc = doc;
    this.w = doc.width;
    this.h = doc.height;
    this.mask = new Uint8Array(this.w * this.h);
    this.baseId = doc.mask_id;     // the stored mask this one started from (based_on)
    this.dirty = false;
    this.saved = doc.reviewed;     // this reviewer already saved a mask for it
    this.poly = [];
    this.cursor = null;
    this.drawing = false;
    this.canvas = document.createElement("canvas");
    this.canvas.width = this.w;
    this.canvas.height = this.h;
    this.canvas.dataset.imageId = doc.id;
    this.canvas.dataset.phase = doc.phase;
    this.canvas.id = "canvas-" + doc.phase;
    this.ctx = this.canvas.getContext("2d");
    this.overlay = document.createElement("canvas");
    this.overlay.width = this.w;
    this.overlay.height = this.h;
    this.octx = this.overlay.getContext("2d");
    this.odata = this.octx.createImageData(this.w, this.h);
    this.frame = 0;
    this.ready = this.load();
    this.bind();
  }

  async load() {
    this.image = await loadImage(api("/api/image/" + this.doc.id + ".png"));
    if (this.baseId != null) {
      const m = await loadImage(api("/api/mask/" + this.baseId + ".png"));
      const c = document.createElement("canvas");
      c.width = this.w;
      c.height = this.h;
      const cx = c.getContext("2d");
      cx.drawImage(m, 0, 0);
      const d = cx.getImageData(0, 0, this.w, this.h).data;
      for (let i = 0; i < this.mask.length; i++) this.mask[i] = d[i * 4] > 127 ? 1 : 0;
    }
    this.rebuild();
  }

  area() {
    let n = 0;
    for (let i = 0; i < this.mask.length; i++) n += this.mask[i];
    return n;
  }

  setPixel(i, v) {
    this.mask[i] = v;
    const o = i * 4;
    if (v) {
      this.odata.data[o] = OVERLAY[0]; this.odata.data[o + 1] = OVERLAY[1];
      this.odata.data[o + 2] = OVERLAY[2]; this.odata.data[o + 3] = OVERLAY[3];
    } else {
      this.odata.data[o + 3] = 0;
    }
  }

  rebuild() {
    for (let i = 0; i < this.mask.length; i++) this.setPixel(i, this.mask[i]);
    this.render();
  }

  snapshot() {
    ui.undo.push({ editor: this, mask: this.mask.slice(), dirty: this.dirty });
    if (ui.undo.length > UNDO_LIMIT) ui.undo.shift();
  }

  stamp(cx, cy, r, v) {
    const x0 = Math.max(0, Math.floor(cx - r)), x1 = Math.min(this.w - 1, Math.ceil(cx + r));
    const y0 = Math.max(0, Math.floor(cy - r)), y1 = Math.min(this.h - 1, Math.ceil(cy + r));
    const r2 = r * r;
    for (let y = y0; y <= y1; y++) {
      const dy = y + 0.5 - cy;
      for (let x = x0; x <= x1; x++) {
        const dx = x + 0.5 - cx;
        if (dx * dx + dy * dy <= r2) this.setPixel(y * this.w + x, v);
      }
    }
  }

  line(a, b, v) {
    const d = Math.hypot(b.x - a.x, b.y - a.y);
    const steps = Math.max(1, Math.ceil(d)); // a stamp per image pixel: smooth edges
    for (let k = 1; k <= steps; k++) {
      this.stamp(a.x + (b.x - a.x) * k / steps, a.y + (b.y - a.y) * k / steps, ui.size, v);
    }
  }

  fillPolygon() {
    const pts = this.poly.filter((p, i, all) => i === 0 || Math.hypot(p.x - all[i - 1].x, p.y - all[i - 1].y) > 0.5);
    this.poly = [];
    if (pts.length < 3) {
      setStatus("a polygon needs at least 3 points", true);
      this.render();
      return;
    }
    this.snapshot();
    const c = document.createElement("canvas");
    c.width = this.w;
    c.height = this.h;
    const cx = c.getContext("2d");
    cx.fillStyle = "#fff";
    cx.beginPath();
    cx.moveTo(pts[0].x, pts[0].y);
    for (const p of pts.slice(1)) cx.lineTo(p.x, p.y);
    cx.closePath();
    cx.fill();
    const d = cx.getImageData(0, 0, this.w, this.h).data;
    for (let i = 0; i < this.mask.length; i++) if (d[i * 4 + 3] > 127) this.setPixel(i, 1);
    this.changed();
  }

  changed() {
    this.dirty = true;
    this.render();
    showInfo(this);
    showTitle();
  }

  toImage(ev) {
    const r = this.canvas.getBoundingClientRect();
    return { x: (ev.clientX - r.left) * this.w / r.width, y: (ev.clientY - r.top) * this.h / r.height };
  }

  bind() {
    const c = this.canvas;
    c.addEventListener("mousedown", (ev) => {
      if (ev.button !== 0) return;
      ev.preventDefault();
      ui.active = this;
      const p = this.toImage(ev);
      if (ui.roi) { startRoiDrag(this, p); return; }
      if (ui.tool === "polygon") {
        if (ev.detail >= 2) return; // the clicks of a double-click add no points
        this.poly.push(p);
        this.render();
        return;
      }
      this.snapshot();
      this.drawing = true;
      this.last = p;
      this.stamp(p.x, p.y, ui.size, ui.tool === "brush" ? 1 : 0);
      this.changed();
    });
    c.addEventListener("mousemove", (ev) => {
      ui.active = this;
      const p = this.toImage(ev);
      this.cursor = p;
      if (this.drawing) {
        this.line(this.last, p, ui.tool === "brush" ? 1 : 0);
        this.last = p;
        this.dirty = true;
      }
      this.render();
    });
    c.addEventListener("mouseleave", () => { this.cursor = null; this.render(); });
    c.addEventListener("dblclick", (ev) => {
      if (ui.tool === "polygon") { ev.preventDefault(); this.fillPolygon(); }
    });
    window.addEventListener("mouseup", () => {
      if (this.drawing) { this.drawing = false; this.changed(); }
    });
  }

  render() {
    if (this.frame) return;
    this.frame = requestAnimationFrame(() => { this.frame = 0; this.draw(); });
  }

  draw() {
    const ctx = this.ctx;
    ctx.clearRect(0, 0, this.w, this.h);
    if (this.image) ctx.drawImage(this.image, 0, 0);
    if (ui.showMask) {
      this.octx.putImageData(this.odata, 0, 0);
      ctx.drawImage(this.overlay, 0, 0);
    }
    const px = this.w / Math.max(1, this.canvas.getBoundingClientRect().width); // one screen pixel
    this.drawRoi(px);
    if (this.poly.length) {
      ctx.strokeStyle = "#ffd400";
      ctx.fillStyle = "#ffd400";
      ctx.lineWidth = 2 * px;
      ctx.beginPath();
      ctx.moveTo(this.poly[0].x, this.poly[0].y);
      for (const p of this.poly.slice(1)) ctx.lineTo(p.x, p.y);
      if (this.cursor) ctx.lineTo(this.cursor.x, this.cursor.y);
      ctx.stroke();
      for (const p of this.poly) { ctx.beginPath(); ctx.arc(p.x, p.y, 3 * px, 0, 2 * Math.PI); ctx.fill(); }
    }
    if (this.cursor && ui.tool !== "polygon" && !ui.roi) {
      ctx.strokeStyle = ui.tool === "brush" ? "#00e0ff" : "#ff5a5a";
      ctx.lineWidth = 1.5 * px;
      ctx.beginPath();
      ctx.arc(this.cursor.x, this.cursor.y, ui.size, 0, 2 * Math.PI);
      ctx.stroke();
    }
  }

  drawRoi(px) {
    const cam = ui.cameras[this.doc.view];
    const draft = ui.roi && ui.roi.view === this.doc.view ? ui.roi.rect : null;
    const ctx = this.ctx;
    ctx.save();
    ctx.lineWidth = 2 * px;
    if (cam && cam.roi) {
      ctx.strokeStyle = ROI_COLOR;
      ctx.strokeRect(...cam.roi);
    }
    if (draft && draft[2] > 0 && draft[3] > 0) {
      ctx.strokeStyle = ROI_DRAFT;
      ctx.setLineDash([6 * px, 4 * px]);
      ctx.strokeRect(...draft);
    }
    ctx.restore();
  }

  pngDataUrl() {
    const c = document.createElement("canvas");
    c.width = this.w;
    c.height = this.h;
    const cx = c.getContext("2d");
    const img = cx.createImageData(this.w, this.h);
    for (let i = 0; i < this.mask.length; i++) {
      const v = this.mask[i] ? 255 : 0, o = i * 4;
      img.data[o] = v; img.data[o + 1] = v; img.data[o + 2] = v; img.data[o + 3] = 255;
    }
    cx.putImageData(img, 0, 0);
    return c.toDataURL("image/png");
  }
}

function editorFor(doc) {
  if (!doc) return null;
  let e = ui.editors.get(doc.id);
  if (!e) { e = new Editor(doc); ui.editors.set(doc.id, e); }
  return e;
}

function currentEditors() {
  const p = ui.pairs[ui.index];
  return p ? [editorFor(p.before), editorFor(p.after)].filter(Boolean) : [];
}

function fmtScore(s, label) {
  if (!s) return null;
  if (s.percent == null) return label + ": not scored (" + s.reason + ")";
  return label + " " + s.percent.toFixed(1) + " % (" + s.before_px + " → " + s.after_px + " px)";
}

function showScore(pair) {
  const parts = [];
  const r = fmtScore(pair.scores && pair.scores.reviewed, "reviewed by " + ui.reviewer);
  const a = fmtScore(pair.scores && pair.scores.automatic, "automatic");
  if (r) parts.push(r);
  if (a) parts.push(a);
  $("score").textContent = pair.view + " view cleaned: " + (parts.length ? parts.join(" · ") : "no score yet (needs both masks)");
}

function showInfo(e) {
  const el = $("info-" + e.doc.phase);
  if (!el) return;
  const src = e.doc.mask_source ? "mask v" + e.doc.mask_version + " " + e.doc.mask_source : "no mask yet (empty)";
  const state = e.dirty ? '<span class="dirty">unsaved changes</span>' : (e.saved ? '<span class="ok">reviewed</span>' : "not reviewed yet");
  el.innerHTML = "";
  const span = document.createElement("span");
  span.textContent = e.area() + " px cream · " + src + " · " + e.doc.name + " · ";
  el.appendChild(span);
  el.insertAdjacentHTML("beforeend", state);
  if (e.doc.doubtful) {  // the segmentation's doubt: this view's score waits for the review
    const doubt = document.createElement("div");
    doubt.className = "doubt";
    doubt.textContent = "automatic mask doubtful: " + (e.doc.doubts.join("; ") || "low confidence") + " (its score waits for your review)";
    el.appendChild(doubt);
  }
}

function showTitle() {
  const p = ui.pairs[ui.index];
  const t = $("pair-title");
  if (!p) { t.textContent = "no images in this study yet"; return; }
  t.textContent = p.participant + " · slot " + p.slot + " · attempt " + p.attempt + " · " + p.view + " view  (pair " +
    (ui.index + 1) + " of " + ui.pairs.length + ")";
  if (currentEditors().some((e) => e.dirty)) {
    const u = document.createElement("span");
    u.className = "unsaved";
    u.textContent = "unsaved";
    t.appendChild(u);
  }
}

function fitSize(el, w, h, box) {
  const maxW = box.clientWidth || 560;
  const maxH = Math.max(200, window.innerHeight - 350);
  const s = Math.min(maxW / w, maxH / h);
  el.style.width = Math.floor(w * s) + "px";
  el.style.height = Math.floor(h * s) + "px";
}

function fitCanvas(e, box) {
  fitSize(e.canvas, e.w, e.h, box);
}

function fitReference() {
  const frame = $("box-reference").querySelector(".ref-frame");
  if (frame) fitSize(frame, Number(frame.dataset.width), Number(frame.dataset.height), $("box-reference"));
}

// ---- the reference: the bare limb of this view, shown beside the pair (no mask, no editing)

function showReference(p) {
  const box = $("box-reference"), info = $("info-reference");
  box.innerHTML = "";
  info.textContent = "";
  if (!p) return;
  const ref = p.reference;
  if (!ref) {
    const m = document.createElement("div");
    m.className = "missing";
    m.textContent = "no reference taken of this limb's " + p.view + " view";
    box.appendChild(m);
    info.textContent = "skingrip capture --when reference takes one (before the limb's next cream)";
    return;
  }
  const frame = document.createElement("div");
  frame.className = "ref-frame";
  frame.dataset.width = String(ref.width);
  frame.dataset.height = String(ref.height);
  const img = document.createElement("img");
  img.id = "reference-img";
  img.alt = "reference: the bare limb, " + p.view + " view, no cream";
  img.dataset.imageId = String(ref.id);
  img.style.width = img.style.height = "100%";
  img.addEventListener("error", () => setStatus("could not load the reference " + ref.name, true));
  img.src = api("/api/image/" + ref.id + ".png");
  const outline = document.createElement("div");
  outline.className = "roi-outline";
  frame.append(img, outline);
  box.appendChild(frame);
  fitReference();
  const when = (ref.captured_at || "").replace("T", " ").slice(0, 16);
  info.textContent = ref.name + " · taken " + when + (ref.slot !== p.slot ? " for slot " + ref.slot : "") +
    " · no mask: the limb without cream";
  showReferenceRoi();
}

function showReferenceRoi() {
  const outline = $("box-reference").querySelector(".roi-outline");
  const p = ui.pairs[ui.index];
  if (!outline || !p || !p.reference) return;
  const cam = ui.cameras[p.view];
  const roi = cam && cam.roi;
  outline.hidden = !roi;
  if (!roi) return;
  const w = p.reference.width, h = p.reference.height;
  outline.style.left = (100 * roi[0] / w) + "%";
  outline.style.top = (100 * roi[1] / h) + "%";
  outline.style.width = (100 * roi[2] / w) + "%";
  outline.style.height = (100 * roi[3] / h) + "%";
}

// ---- the view's region of interest: r, drag a rectangle on the before or after image, Enter saves

function showRoiInfo() {
  const p = ui.pairs[ui.index];
  const el = $("roi");
  if (!p) { el.textContent = ""; return; }
  const cam = ui.cameras[p.view];
  const v = p.view;
  if (ui.roi) {
    const r = ui.roi.rect;
    el.textContent = "drawing the " + v + " view's region of interest" + (r ? " " + r.join(",") + " (x,y,w,h px)" : "") +
      ": drag a rectangle on the before or after image, Enter saves it, Esc cancels";
  } else if (!cam) {
    el.textContent = "no " + v + " camera is set in this study (skingrip devices set --camera " + v +
      "=SOURCE): its region of interest cannot be stored";
  } else if (cam.roi) {
    el.textContent = v + " view's region of interest: " + cam.roi.join(",") + " (x,y,w,h px; r redraws it)";
  } else {
    el.textContent = "no region of interest for the " + v + " view: the whole image is searched (r draws one)";
  }
}

function renderPair() {
  for (const e of currentEditors()) e.render();
  showReferenceRoi();
  showRoiInfo();
}

function startRoi() {
  const p = ui.pairs[ui.index];
  if (!p || !(p.before || p.after)) return;
  ui.roi = { view: p.view, editor: null, start: null, rect: null, dragging: false };
  $("roi-draw").classList.add("active");
  document.body.dataset.roi = "drawing";
  setStatus("drag the " + p.view + " view's region of interest on the before or after image; Enter saves it, Esc cancels");
  renderPair();
}

function endRoi() {
  ui.roi = null;
  $("roi-draw").classList.remove("active");
  delete document.body.dataset.roi;
  renderPair();
}

function startRoiDrag(editor, p) {
  Object.assign(ui.roi, { editor, start: p, rect: null, dragging: true });
  renderPair();
}

function roiRect(a, b, w, h) {
  const x = (v) => Math.round(Math.max(0, Math.min(w, v)));
  const y = (v) => Math.round(Math.max(0, Math.min(h, v)));
  const x0 = x(Math.min(a.x, b.x)), x1 = x(Math.max(a.x, b.x));
  const y0 = y(Math.min(a.y, b.y)), y1 = y(Math.max(a.y, b.y));
  return [x0, y0, x1 - x0, y1 - y0];
}

function dragRoi(ev, done) {
  const d = ui.roi;
  if (!d || !d.dragging) return;
  const e = d.editor;
  d.rect = roiRect(d.start, e.toImage(ev), e.w, e.h);
  if (done) {
    d.dragging = false;
    const ok = d.rect[2] > 0 && d.rect[3] > 0;
    setStatus(ok ? "region of interest " + d.rect.join(",") + " (x,y,w,h px): Enter saves it, Esc cancels"
      : "drag a rectangle, not a point (Esc cancels)", !ok);
  }
  renderPair();
}

async function saveRoi() {
  const d = ui.roi;
  if (ui.roiSaving || !d) return;
  if (!d.rect || d.rect[2] < 1 || d.rect[3] < 1) { setStatus("drag a rectangle on the image first (Esc cancels)", true); return; }
  ui.roiSaving = true;
  setStatus("saving the region of interest…");
  try {
    const resp = await fetch(api("/api/camera/" + encodeURIComponent(d.view) + "/roi"), {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ roi: d.rect, image_id: d.editor.doc.id }),
    });
    const body = await resp.json().catch(() => ({ error: "the server answered " + resp.status }));
    if (!resp.ok) throw new Error(body.error || ("the server answered " + resp.status));
    ui.cameras = body.cameras;
    endRoi();
    setStatus("saved the " + body.view + " view's region of interest: " + body.roi.join(",") + " (x,y,w,h px)");
    document.body.dataset.roiSaves = String(Number(document.body.dataset.roiSaves || 0) + 1);
  } catch (err) {
    setStatus("region of interest not saved: " + (err.message || err), true);  // the draft stays: redraw, or Esc
  } finally {
    ui.roiSaving = false;
  }
}

async function showPair() {
  const p = ui.pairs[ui.index];
  showTitle();
  $("pair-select").value = String(ui.index);
  for (const phase of ["before", "after"]) {
    const box = $("box-" + phase);
    box.innerHTML = "";
    $("info-" + phase).textContent = "";
    const doc = p && p[phase];
    if (!doc) {
      const m = document.createElement("div");
      m.className = "missing";
      m.textContent = p ? "no " + phase + " image" : "";
      box.appendChild(m);
      continue;
    }
    const e = editorFor(doc);
    box.appendChild(e.canvas);
    fitCanvas(e, box);
  }
  showReference(p);
  showRoiInfo();
  for (const e of currentEditors()) {
    try {
      await e.ready;
    } catch (err) {
      setStatus(String(err.message || err), true);
    }
    if (ui.pairs[ui.index] !== p) return; // moved on meanwhile
    showInfo(e);
    e.render();
  }
  if (p) showScore(p);
  document.body.dataset.pair = String(ui.index);
}

function setTool(t) {
  ui.tool = t;
  for (const b of document.querySelectorAll("button.tool")) b.classList.toggle("active", b.dataset.tool === t);
  for (const e of ui.editors.values()) { if (t !== "polygon") e.poly = []; e.render(); }
  document.body.dataset.tool = t;
}

function setSize(s) {
  ui.size = Math.max(1, Math.min(200, Math.round(s)));
  $("size").textContent = String(ui.size);
  for (const e of ui.editors.values()) e.render();
}

function showProgress(pr) {
  $("progress").textContent = pr.text;
}

function undo() {
  const u = ui.undo.pop();
  if (!u) { setStatus("nothing to undo"); return; }
  u.editor.mask.set(u.mask);
  u.editor.dirty = u.dirty;
  u.editor.rebuild();
  if (u.editor.canvas.isConnected) showInfo(u.editor);
  showTitle();
  setStatus("undone");
}

async function save() {
  if (ui.saving) return;
  const p = ui.pairs[ui.index];
  if (!p) return;
  const todo = currentEditors().filter((e) => e.dirty || !e.saved);
  if (!todo.length) { setStatus("nothing to save: this pair is already saved"); return; }
  ui.saving = true;
  setStatus("saving…");
  const done = [];
  try {
    for (const e of todo) {
      await e.ready;
      const resp = await fetch(api("/api/image/" + e.doc.id + "/mask"), {
        method: "POST",
        headers: { "Content-Type": "application/json" },
        body: JSON.stringify({ mask: e.pngDataUrl(), based_on: e.baseId }),
      });
      const body = await resp.json().catch(() => ({ error: "the server answered " + resp.status }));
      if (!resp.ok) throw new Error(body.error || ("the server answered " + resp.status));
      e.baseId = body.mask_id;
      e.doc = body.image;
      e.dirty = false;
      e.saved = true;
      p[e.doc.phase] = body.image;
      p.scores = body.scores;
      showInfo(e);
      showProgress(body.progress);
      done.push(e.doc.phase + " " + body.cream_px + " px (v" + body.version + ")");
    }
    showScore(p);
    showTitle();
    refreshSelect();
    setStatus("saved " + p.participant + " slot " + p.slot + " attempt " + p.attempt + " " + p.view + ": " + done.join(", "));
    document.body.dataset.saves = String(Number(document.body.dataset.saves || 0) + 1);
  } catch (err) {
    setStatus("not saved: " + (err.message || err), true);
  } finally {
    ui.saving = false;
  }
}

function go(delta) {
  if (!ui.pairs.length) return;
  if (ui.roi) endRoi();  // a region of interest not saved is dropped
  ui.index = Math.max(0, Math.min(ui.pairs.length - 1, ui.index + delta));
  setStatus("");
  showPair();
}

function refreshSelect() {
  const sel = $("pair-select");
  sel.innerHTML = "";
  ui.pairs.forEach((p, i) => {
    const o = document.createElement("option");
    const done = [p.before, p.after].filter(Boolean).every((d) => d.reviewed);
    o.value = String(i);
    o.textContent = (done ? "✓ " : "  ") + p.participant + " s" + p.slot + " a" + p.attempt + " " + p.view;
    sel.appendChild(o);
  });
  sel.value = String(ui.index);
}

function onKey(ev) {
  if (ev.target && (ev.target.tagName === "INPUT" || ev.target.tagName === "TEXTAREA")) return;
  if (ev.ctrlKey || ev.metaKey || ev.altKey) return;
  const k = ev.key;
  const actions = {
    b: () => setTool("brush"),
    e: () => setTool("eraser"),
    p: () => setTool("polygon"),
    "[": () => setSize(ui.size - Math.max(1, Math.round(ui.size * 0.2))),
    "]": () => setSize(ui.size + Math.max(1, Math.round(ui.size * 0.2))),
    s: () => save(),
    n: () => go(1),
    ArrowRight: () => go(1),
    ArrowLeft: () => go(-1),
    z: () => undo(),
    o: () => { ui.showMask = !ui.showMask; for (const e of ui.editors.values()) e.render(); setStatus(ui.showMask ? "mask shown" : "mask hidden (o shows it)"); },
    r: () => startRoi(),
    Enter: () => {
      if (ui.roi) { saveRoi(); return; }
      const e = ui.active;
      if (e && ui.tool === "polygon" && e.poly.length) e.fillPolygon();
    },
    Escape: () => {
      if (ui.roi) { endRoi(); setStatus("region of interest not changed"); return; }
      for (const e of ui.editors.values()) { e.poly = []; e.render(); }
      setStatus("polygon cancelled");
    },
  };
  const f = actions[k.length === 1 ? k.toLowerCase() : k];
  if (f) { ev.preventDefault(); if (ev.target && ev.target.tagName === "SELECT") ev.target.blur(); f(); }
}

async function init() {
  document.addEventListener("keydown", onKey);
  for (const b of document.querySelectorAll("button.tool")) b.addEventListener("click", () => setTool(b.dataset.tool));
  $("size-down").addEventListener("click", () => setSize(ui.size - Math.max(1, Math.round(ui.size * 0.2))));
  $("size-up").addEventListener("click", () => setSize(ui.size + Math.max(1, Math.round(ui.size * 0.2))));
  $("undo").addEventListener("click", undo);
  $("save").addEventListener("click", save);
  $("prev").addEventListener("click", () => go(-1));
  $("next").addEventListener("click", () => go(1));
  $("roi-draw").addEventListener("click", startRoi);
  $("pair-select").addEventListener("change", (ev) => {
    ui.index = Number(ev.target.value);
    ev.target.blur();
    if (ui.roi) endRoi();
    setStatus("");
    showPair();
  });
  window.addEventListener("mousemove", (ev) => dragRoi(ev, false));
  window.addEventListener("mouseup", (ev) => dragRoi(ev, true));
  window.addEventListener("resize", () => {
    for (const phase of ["before", "after"]) {
      const c = $("box-" + phase).querySelector("canvas");
      if (c) fitCanvas(ui.editors.get(Number(c.dataset.imageId)), $("box-" + phase));
    }
    fitReference();
  });
  for (const b of document.querySelectorAll("button")) b.addEventListener("mouseup", () => b.blur());
  setTool("brush");
  setSize(ui.size);
  try {
    const resp = await fetch(api("/api/state"));
    const st = await resp.json();
    if (!resp.ok) throw new Error(st.error || ("the server answered " + resp.status));
    ui.reviewer = st.reviewer;
    ui.pairs = st.pairs;
    ui.cameras = st.cameras || {};
    $("study").textContent = "study " + st.study;
    $("reviewer").textContent = "reviewer " + st.reviewer;
    showProgress(st.progress);
    refreshSelect();
    await showPair();
    document.body.dataset.ready = "1";
  } catch (err) {
    setStatus("could not load the study: " + (err.message || err), true);
  }
}

init();
