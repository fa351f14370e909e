/* denoisebench report viewer: plain JS, no dependencies, works from file://.
 *
 * Each scene gets one viewer with three panels that share zoom and pan:
 *   A: the chosen method (with the A/B toggle, panel B's image in its place; with the wipe, B's image
 *      over the part right of the wipe line),
 *   B: any method, the reference or the noisy input,
 *   C: an error map of the chosen method (FLIP or relMSE, with its scale), or |A - B| (the two previews
 *      composited with mix-blend-mode: difference, which needs no pixel access and so works from file://).
 * Exposure is an SVG filter that scales the sRGB previews in linear light
 * (color-interpolation-filters: linearRGB); values clipped in a preview stay clipped.
 */
(function () {
  "use strict";
  var DATA = JSON.parse(document.getElementById("report-data").textContent);
  var viewers = [];
  var active = null;

  function pad4(i) { return ("000" + i).slice(-4); }
  function el(tag, attrs, kids) {
    var e = document.createElement(tag);
    if (attrs) Object.keys(attrs).forEach(function (k) {
      if (k === "text") e.textContent = attrs[k];
      else if (k === "cls") e.className = attrs[k];
      else e.setAttribute(k, attrs[k]);
    });
    (kids || []).forEach(function (c) { if (c) e.appendChild(typeof c === "string" ? document.createTextNode(c) : c); });
    return e;
  }
  function button(label, key, title) {
    var b = el("button", { cls: "b", type: "button", title: title || "" });
    if (key) b.appendChild(el("kbd", { text: key }));
    b.appendChild(document.createTextNode(label));
    return b;
  }

  function Viewer(root, scene) {
    var self = this;
    this.root = root; this.s = scene;
    // The frames the viewer offers: all, or those a self-contained (report --embed) page carries.
    this.list = scene.frame_list || null;
    this.method = 0; this.frame = this.list ? this.list[0] : (scene.warmup < scene.frames ? scene.warmup : 0);
    this.ab = false; this.ev = 0;
    this.right = "reference"; this.err = "flip"; this.wipe = 0; this.gain = 4;
    this.zoom = { s: 1, x: 0, y: 0, fit: true };
    this.timer = null;
    var sources = scene.methods.filter(function (m) { return m.ok; });
    this.sources = sources;
    // open on the first denoiser proper, not on a baseline or an input
    for (var k = 0; k < sources.length; k++) {
      if (!sources[k].baseline) { this.method = k; break; }
    }
    var fid = "exposure-" + scene.dir.replace(/[^A-Za-z0-9_-]/g, "_");
    this.filterId = fid;
    var svgns = "http://www.w3.org/2000/svg";
    var fsvg = document.createElementNS(svgns, "svg");
    fsvg.setAttribute("width", "0"); fsvg.setAttribute("height", "0");
    fsvg.setAttribute("style", "position:absolute");
    var f = document.createElementNS(svgns, "filter");
    f.setAttribute("id", fid); f.setAttribute("color-interpolation-filters", "linearRGB");
    var ct = document.createElementNS(svgns, "feComponentTransfer");
    this.funcs = ["feFuncR", "feFuncG", "feFuncB"].map(function (n) {
      var fn = document.createElementNS(svgns, n);
      fn.setAttribute("type", "linear"); fn.setAttribute("slope", "1"); ct.appendChild(fn); return fn;
    });
    f.appendChild(ct); fsvg.appendChild(f); root.appendChild(fsvg);

    // toolbar: methods
    var mg = el("div", { cls: "group" }, [el("label", { text: "Method" })]);
    this.mbtns = sources.map(function (m, i) {
      var b = button(m.label, i < 9 ? String(i + 1) : "", "show " + m.label + (i < 9 ? " (key " + (i + 1) + ")" : ""));
      b.dataset.method = m.name;
      b.addEventListener("click", function () { self.setMethod(i); });
      mg.appendChild(b); return b;
    });
    scene.methods.forEach(function (m) {
      if (!m.ok) {
        var b = button(m.label + " (failed)", "", m.error || "failed"); b.disabled = true; mg.appendChild(b);
      }
    });
    this.abBtn = button("A/B", "R", "show panel B's image in panel A, and back (key R)");
    this.abBtn.addEventListener("click", function () { self.toggleAB(); });
    mg.appendChild(this.abBtn);

    // toolbar: frames and exposure
    var fg = el("div", { cls: "group" });
    this.play = button("Play", "Space", "play the sequence (space)");
    this.play.addEventListener("click", function () { self.togglePlay(); });
    this.slider = el("input", { type: "range", min: "0", max: String((this.list ? this.list.length : scene.frames) - 1),
      value: "0", step: "1",
      cls: "frame-slider", "aria-label": "frame" });
    this.slider.addEventListener("input", function () {
      var k = parseInt(self.slider.value, 10); self.setFrame(self.list ? self.list[k] : k);
    });
    this.flabel = el("span", { cls: "val" });
    fg.appendChild(el("label", { text: "Frame" })); fg.appendChild(this.slider); fg.appendChild(this.flabel);
    fg.appendChild(this.play);
    var eg = el("div", { cls: "group" });
    this.exp = el("input", { type: "range", min: "-6", max: "6", step: "0.25", value: "0", "aria-label": "exposure" });
    this.exp.addEventListener("input", function () { self.setExposure(parseFloat(self.exp.value)); });
    this.elabel = el("span", { cls: "val" });
    var er = button("0 EV", "", "reset exposure");
    er.addEventListener("click", function () { self.setExposure(0); });
    var zr = button("Fit", "0", "reset zoom and pan (key 0, or double-click)");
    zr.addEventListener("click", function () { self.fit(); });
    eg.appendChild(el("label", { text: "Exposure" })); eg.appendChild(this.exp); eg.appendChild(this.elabel);
    eg.appendChild(er); eg.appendChild(zr);
    var wg = el("div", { cls: "group" });
    this.wipeIn = el("input", { type: "range", min: "0", max: "100", step: "1", value: "0", cls: "wipe-slider",
      "aria-label": "wipe", title: "wipe: panel B's image over panel A, right of the line (0: off)" });
    this.wipeIn.addEventListener("input", function () { self.setWipe(parseInt(self.wipeIn.value, 10)); });
    this.wlabel = el("span", { cls: "val" });
    wg.appendChild(el("label", { text: "Wipe A|B" })); wg.appendChild(this.wipeIn); wg.appendChild(this.wlabel);
    eg.appendChild(wg);
    var bar = el("div", { cls: "vbar" }, [mg]);
    var bar2 = el("div", { cls: "vbar" }, [fg, eg]);
    root.appendChild(bar); root.appendChild(bar2);

    // panels
    var panels = el("div", { cls: "panels" });
    function mkPanel(capKids) {
      var cap = el("div", { cls: "cap" }, capKids);
      var pv = el("div", { cls: "pv" });
      pv.style.aspectRatio = scene.width + " / " + scene.height;
      var img = el("img", { alt: "", draggable: "false", width: String(scene.width), height: String(scene.height) });
      pv.appendChild(img);
      var p = el("div", { cls: "panel" }, [cap, pv]);
      panels.appendChild(p);
      return { cap: cap, pv: pv, img: img, panel: p };
    }
    this.capA = el("b");
    this.A = mkPanel([this.capA, el("span", { cls: "muted", text: "A" })]);
    this.A.img.classList.add("view-main");
    this.rsel = el("select", { "aria-label": "panel B image" });
    [["reference", "Reference"]].concat(sources.filter(function (m) { return m.name !== "reference"; })
      .map(function (m) { return [m.name, m.label]; })).forEach(function (o) {
      self.rsel.appendChild(el("option", { value: o[0], text: o[1] }));
    });
    this.rsel.addEventListener("change", function () { self.right = self.rsel.value; self.update(); });
    this.B = mkPanel([this.rsel, el("span", { cls: "muted", text: "B" })]);
    this.B.img.classList.add("view-b");
    this.esel = el("select", { "aria-label": "error map" });
    [["flip", "FLIP error (LDR)"], ["relmse", "relMSE heat map"], ["diff", "|A − B| (×4)"]].forEach(function (o) {
      self.esel.appendChild(el("option", { value: o[0], text: o[1] }));
    });
    this.esel.addEventListener("change", function () { self.err = self.esel.value; self.update(); });
    this.capC = el("span", { cls: "muted" });
    this.C = mkPanel([this.esel, this.capC]);
    this.C.img.classList.add("view-err");
    this.na = el("div", { cls: "na", text: "no error map for this image" });
    this.C.pv.appendChild(this.na);
    // |A - B|: B's preview over A's, blended by difference, the pair brightened by `gain`
    this.C.img2 = el("img", { alt: "", draggable: "false", width: String(scene.width), height: String(scene.height),
      cls: "diff-top" });
    this.C.pv.appendChild(this.C.img2);
    // the wipe: B's image over A, clipped in panel coordinates to the right of the line
    this.wipeBox = el("div", { cls: "wipe" });
    this.A.img2 = el("img", { alt: "", draggable: "false", width: String(scene.width), height: String(scene.height) });
    this.wipeBox.appendChild(this.A.img2);
    this.wipeLine = el("div", { cls: "wipe-line" });
    this.A.pv.appendChild(this.wipeBox); this.A.pv.appendChild(this.wipeLine);
    this.scaleLo = el("span"); this.scaleHi = el("span");
    this.scaleBar = el("div", { cls: "bar" });
    this.scaleBar.style.background = DATA.gradient;
    this.C.panel.appendChild(el("div", { cls: "scale" }, [this.scaleLo, this.scaleBar, this.scaleHi]));
    root.appendChild(panels);
    var hint = el("div", { cls: "hint" });
    root.appendChild(hint);
    hint.innerHTML = "<kbd>1</kbd>…<kbd>" + Math.min(9, sources.length) + "</kbd> method · <kbd>←</kbd><kbd>→</kbd> frame · " +
      "<kbd>Space</kbd> play · <kbd>R</kbd> A/B (panel B's image in A) · <kbd>W</kbd> wipe · <kbd>E</kbd> cycle error map · " +
      "<kbd>+</kbd><kbd>−</kbd> exposure · wheel zoom, drag pan (all panels together), double-click or <kbd>0</kbd> fit.";

    [this.A, this.B, this.C].forEach(function (p) { self.bindZoom(p.pv); });
    root.addEventListener("mousedown", function () { setActive(self); });
    root.addEventListener("focusin", function () { setActive(self); });
    window.addEventListener("resize", function () { if (self.zoom.fit) self.fit(); else self.applyZoom(); });

    // plots follow the frame; clicking a plot picks the frame
    this.plots = Array.prototype.slice.call(document.querySelectorAll('[data-plots="' + scene.dir + '"] g.plot-area'));
    this.plots.forEach(function (g) {
      g.parentNode.addEventListener("click", function (ev) {
        var svg = g.ownerSVGElement || g.parentNode;
        var r = svg.getBoundingClientRect();
        var vb = svg.viewBox.baseVal;
        var x = (ev.clientX - r.left) / r.width * vb.width;
        var left = parseFloat(g.dataset.left), w = parseFloat(g.dataset.width);
        var x0 = parseFloat(g.dataset.x0), x1 = parseFloat(g.dataset.x1);
        var fr = Math.round(x0 + (x - left) / w * (x1 - x0));
        if (fr >= 0 && fr < scene.frames) { self.setFrame(fr); setActive(self); }
      });
    });
    this.setExposure(0);
    this.update();
    requestAnimationFrame(function () { self.fit(); });
  }

  Viewer.prototype.src = function (dir, i) {
    var path = dir + "/" + pad4(i) + ".png";
    return DATA.images ? (DATA.images[path] || "") : path;  // a self-contained page carries its images
  };
  Viewer.prototype.cur = function () { return this.sources[this.method]; };
  Viewer.prototype.setMethod = function (i) {
    if (i < 0 || i >= this.sources.length) return;
    this.method = i; this.ab = false; this.update();
  };
  Viewer.prototype.toggleAB = function () { this.ab = !this.ab; this.update(); };
  Viewer.prototype.setWipe = function (pct) {
    this.wipe = Math.max(0, Math.min(100, pct)); this.wipeIn.value = String(this.wipe); this.update();
  };
  Viewer.prototype.bSource = function () {
    var r = this.right, s = this.s;
    if (r === "reference") return { png: s.reference, label: "Reference" };
    for (var k = 0; k < this.sources.length; k++) if (this.sources[k].name === r) return this.sources[k];
    return { png: s.reference, label: "Reference" };
  };
  Viewer.prototype.setFrame = function (i) {
    var n = this.s.frames;
    i = ((i % n) + n) % n;
    if (this.list) {  // the nearest frame the page carries
      var best = this.list[0];
      this.list.forEach(function (f) { if (Math.abs(f - i) < Math.abs(best - i)) best = f; });
      i = best;
    }
    this.frame = i; this.update();
  };
  Viewer.prototype.step = function (d) {
    if (!this.list) { this.setFrame(this.frame + d); return; }
    var k = this.list.indexOf(this.frame), n = this.list.length;
    this.frame = this.list[((k + d) % n + n) % n]; this.update();
  };
  Viewer.prototype.togglePlay = function () {
    var self = this;
    if (this.timer) { clearInterval(this.timer); this.timer = null; this.play.classList.remove("on");
      this.play.lastChild.textContent = "Play"; return; }
    this.play.classList.add("on"); this.play.lastChild.textContent = "Pause";
    this.timer = setInterval(function () { self.step(1); }, 1000 / (DATA.fps || 12));
  };
  Viewer.prototype.setExposure = function (ev) {
    this.ev = Math.max(-6, Math.min(6, ev));
    this.exp.value = String(this.ev);
    var slope = String(Math.pow(2, this.ev));
    this.funcs.forEach(function (f) { f.setAttribute("slope", slope); });
    this.elabel.textContent = (this.ev >= 0 ? "+" : "") + this.ev.toFixed(2) + " EV";
    var filt = this.ev === 0 ? "" : "url(#" + this.filterId + ")";
    this.A.img.style.filter = filt; this.B.img.style.filter = filt; this.A.img2.style.filter = filt;
  };
  Viewer.prototype.update = function () {
    var s = this.s, m = this.cur(), i = this.frame;
    this.slider.value = String(this.list ? this.list.indexOf(i) : i);
    this.flabel.textContent = i + " / " + (s.frames - 1) + (i < s.warmup ? " (warm-up)" : "");
    this.mbtns.forEach(function (b, j) { b.classList.toggle("on", j === this.method); }, this);
    this.abBtn.classList.toggle("on", this.ab);
    if (!m) return;
    var b = this.bSource(), showB = this.ab;
    var aImg = showB ? b : m, other = showB ? m : b;
    this.A.img.src = this.src(aImg.png, i);
    this.A.img.dataset.method = showB ? (this.right) : m.name;
    this.capA.textContent = aImg.label + (showB ? " (A/B)" : "");
    this.B.img.src = this.src(b.png, i);
    this.B.img.dataset.method = this.right;
    var wiping = this.wipe > 0;
    this.wipeBox.style.display = wiping ? "" : "none"; this.wipeLine.style.display = wiping ? "" : "none";
    if (wiping) {
      this.A.img2.src = this.src(other.png, i);
      this.wipeBox.style.clipPath = "inset(0 0 0 " + (100 - this.wipe) + "%)";
      this.wipeLine.style.left = (100 - this.wipe) + "%";
    }
    this.wlabel.textContent = wiping ? this.wipe + "% " + other.label : "off";
    var diff = this.err === "diff";
    var map = diff ? null : (this.err === "flip" ? m.flip : m.relmse);
    this.C.pv.classList.toggle("diff", diff);
    this.C.pv.style.filter = diff ? "brightness(" + this.gain + ")" : "";
    this.C.img2.style.display = diff ? "" : "none";
    if (diff) {
      this.C.img.style.display = ""; this.na.style.display = "none";
      this.C.img.src = this.src(m.png, i); this.C.img2.src = this.src(b.png, i); this.C.img.style.filter = "";
      this.capC.textContent = "|" + m.label + " − " + b.label + "|";
      this.scaleLo.textContent = "0"; this.scaleHi.textContent = "≥ " + (1 / this.gain).toFixed(2) + " (display-encoded)";
    } else {
      var sc = DATA.scales[this.err];
      if (map) {
        this.C.img.style.display = ""; this.na.style.display = "none";
        this.C.img.src = this.src(map, i);
        this.C.img.style.filter = "url(#magma)";  // the maps are stored as grey levels
      } else {
        this.C.img.style.display = "none"; this.na.style.display = "";
      }
      this.capC.textContent = m.label;
      if (sc.scale === "log10") { this.scaleLo.textContent = "≤" + sc.min.toExponential(0); this.scaleHi.textContent = "≥" + sc.max.toExponential(0) + " (log)"; }
      else { this.scaleLo.textContent = String(sc.min); this.scaleHi.textContent = String(sc.max); }
    }
    this.scaleBar.style.background = diff ? "linear-gradient(to right, #000, #fff)" : DATA.gradient;
    var self = this;
    this.plots.forEach(function (g) {
      var left = parseFloat(g.dataset.left), w = parseFloat(g.dataset.width);
      var x0 = parseFloat(g.dataset.x0), x1 = parseFloat(g.dataset.x1);
      var x = left + (i - x0) / ((x1 - x0) || 1) * w;
      var c = g.querySelector(".cursor");
      if (c) { c.setAttribute("x1", x.toFixed(1)); c.setAttribute("x2", x.toFixed(1)); }
    });
    // preload the next frame of what is on screen, so playback does not stall
    var nxt = this.list ? this.list[(this.list.indexOf(i) + 1) % this.list.length] : (i + 1) % s.frames;
    [aImg.png, b.png, map].forEach(function (d) { if (d) { var im = new Image(); im.src = self.src(d, nxt); } });
  };
  Viewer.prototype.fit = function () {
    var w = this.A.pv.clientWidth || 1;
    this.zoom = { s: w / this.s.width, x: 0, y: 0, fit: true };
    this.applyZoom();
  };
  Viewer.prototype.applyZoom = function () {
    var z = this.zoom, t = "translate(" + z.x + "px," + z.y + "px) scale(" + z.s + ")";
    // nearest-neighbour only when magnifying: pixels stay crisp, downscaled views stay smooth
    var r = z.s >= 1 ? "pixelated" : "auto";
    [this.A, this.B, this.C].forEach(function (p) {
      [p.img, p.img2].forEach(function (im) { if (im) { im.style.transform = t; im.style.imageRendering = r; } });
    });
  };
  Viewer.prototype.zoomAt = function (factor, cx, cy) {
    var z = this.zoom, fitS = (this.A.pv.clientWidth || 1) / this.s.width;
    var ns = Math.max(fitS * 0.5, Math.min(fitS * 64, z.s * factor));
    z.x = cx - (cx - z.x) * (ns / z.s); z.y = cy - (cy - z.y) * (ns / z.s); z.s = ns; z.fit = false;
    this.applyZoom();
  };
  Viewer.prototype.bindZoom = function (pv) {
    var self = this, drag = null;
    pv.addEventListener("wheel", function (ev) {
      ev.preventDefault();
      var r = pv.getBoundingClientRect();
      self.zoomAt(ev.deltaY < 0 ? 1.25 : 0.8, ev.clientX - r.left, ev.clientY - r.top);
    }, { passive: false });
    pv.addEventListener("pointerdown", function (ev) {
      drag = { x: ev.clientX, y: ev.clientY, zx: self.zoom.x, zy: self.zoom.y };
      pv.classList.add("drag");
      if (pv.setPointerCapture) pv.setPointerCapture(ev.pointerId);
    });
    pv.addEventListener("pointermove", function (ev) {
      if (!drag) return;
      self.zoom.x = drag.zx + ev.clientX - drag.x; self.zoom.y = drag.zy + ev.clientY - drag.y; self.zoom.fit = false;
      self.applyZoom();
    });
    function end() { drag = null; pv.classList.remove("drag"); }
    pv.addEventListener("pointerup", end);
    pv.addEventListener("pointercancel", end);
    pv.addEventListener("dblclick", function () { self.fit(); });
  };
  Viewer.prototype.key = function (ev) {
    var k = ev.key;
    if (k >= "1" && k <= "9") { this.setMethod(parseInt(k, 10) - 1); }
    else if (k === "ArrowRight") { this.step(1); }
    else if (k === "ArrowLeft") { this.step(-1); }
    else if (k === " ") { this.togglePlay(); }
    else if (k === "r" || k === "R" || k === "a" || k === "A") { this.toggleAB(); }
    else if (k === "e" || k === "E") {
      this.err = { flip: "relmse", relmse: "diff", diff: "flip" }[this.err]; this.esel.value = this.err; this.update();
    }
    else if (k === "w" || k === "W") { this.setWipe(this.wipe > 0 ? 0 : 50); }
    else if (k === "+" || k === "=") { this.setExposure(this.ev + 0.5); }
    else if (k === "-" || k === "_") { this.setExposure(this.ev - 0.5); }
    else if (k === "0") { this.fit(); }
    else return false;
    return true;
  };

  function setActive(v) {
    if (active === v) return;
    if (active) active.root.classList.remove("active");
    active = v; if (v) v.root.classList.add("active");
  }

  document.addEventListener("keydown", function (ev) {
    if (!active || ev.ctrlKey || ev.metaKey || ev.altKey) return;
    var t = ev.target && ev.target.tagName;
    if (t === "SELECT" || t === "TEXTAREA" || (t === "INPUT" && ev.target.type !== "range")) return;
    if (active.key(ev)) ev.preventDefault();
  });

  // a click on a legend entry hides (or shows again) that series in the scene's plots
  Array.prototype.forEach.call(document.querySelectorAll(".series-legend .toggle"), function (t) {
    t.addEventListener("click", function () {
      var dir = t.parentNode.dataset.legend, off = !t.classList.contains("off");
      t.classList.toggle("off", off);
      Array.prototype.forEach.call(document.querySelectorAll('[data-plots="' + dir + '"] g.series-group'),
        function (g) { if (g.dataset.method === t.dataset.method) g.style.display = off ? "none" : ""; });
    });
  });

  DATA.scenes.forEach(function (scene) {
    var root = document.getElementById("viewer-" + scene.dir);
    if (root && scene.methods.some(function (m) { return m.ok; })) viewers.push(new Viewer(root, scene));
  });
  if (viewers.length) setActive(viewers[0]);
  window.denoisebenchViewers = viewers;
})();
