/* ftgn scene explorer: plays one scene's payload (ftgn.pipeline.explore) on a canvas.
 *
 * Everything is in the scene frame (metres, the AGENT at the origin heading +y, drawn up).
 * window.ftgnExplorer exposes the step, the layers and what the last draw drew (in scene
 * coordinates), so a test can compare the drawing with the scene record. */
(function () {
  'use strict';
  var D = JSON.parse(document.getElementById('ftgn-scene').textContent);
  var A = D.agents, L = D.lanes, E = D.edges, S = D.style, P = D.prediction;
  var nA = A.kind.length, nL = L.offsets.length - 1;
  var tObs = D.time.obs_s.length, nFut = D.future.length / 2, tAll = tObs + nFut;
  var split = Math.max(1, D.time.step_frames);
  var K = P ? P.trajectories.length : 0;
  var KIND_ORDER = [2, 1, 0]; // OTHERS under the AV under the AGENT

  // (frame, agent) -> position; NaN where the agent is not observed at that frame.
  var pos = new Float64Array(tObs * nA * 2).fill(NaN);
  for (var k = 0; k < nA; k++) {
    for (var i = A.offsets[k]; i < A.offsets[k + 1]; i++) {
      var at = (A.frame[i] * nA + k) * 2;
      pos[at] = A.xy[2 * i];
      pos[at + 1] = A.xy[2 * i + 1];
    }
  }
  function px(f, k) { return pos[(f * nA + k) * 2]; }
  function py(f, k) { return pos[(f * nA + k) * 2 + 1]; }
  function kindOf(k) { return S.kinds[String(A.kind[k])]; }

  // The lane waypoint an agent-lane edge is drawn to: the closest one to the agent, in float32
  // arithmetic as pipeline.render.edge_segments finds it (first minimum).
  var f32 = Math.fround;
  function nearestWaypoint(l, x, y) {
    var lo = L.offsets[l], hi = L.offsets[l + 1], best = lo, bd = Infinity;
    for (var i = lo; i < hi; i++) {
      var dx = f32(L.xy[2 * i] - x), dy = f32(L.xy[2 * i + 1] - y);
      var d = f32(f32(dx * dx) + f32(dy * dy));
      if (d < bd) { bd = d; best = i; }
    }
    return best;
  }
  var segCache = {};
  function segments(f) {
    if (segCache[f]) { return segCache[f]; }
    var out = [];
    for (var e = E.offsets[f]; e < E.offsets[f + 1]; e++) {
      var s = E.src[e], d = E.dst[e];
      if (s === d) { continue; } // the AGENT's self-loop
      var x1 = px(f, s), y1 = py(f, s), x2, y2;
      if (d < nA) {
        x2 = px(f, d); y2 = py(f, d);
      } else {
        var w = nearestWaypoint(d - nA, x1, y1);
        x2 = L.xy[2 * w]; y2 = L.xy[2 * w + 1];
      }
      out.push({ frame: f, src: s, dst: d, x1: x1, y1: y1, x2: x2, y2: y2 });
    }
    segCache[f] = out;
    return out;
  }

  // ------------------------------------------------------------------ view
  var canvas = document.getElementById('view'), ctx = canvas.getContext('2d');
  var W = 1, H = 1, dpr = 1;
  var view = { cx: 0, cy: 0, scale: 1 };
  var stage = document.getElementById('stage');
  function resize() {
    // Whole CSS pixels, so the canvas never ends in a blended half row.
    var r = stage.getBoundingClientRect();
    dpr = window.devicePixelRatio || 1;
    W = Math.max(Math.floor(r.width), 1); H = Math.max(Math.floor(r.height), 1);
    canvas.style.width = W + 'px'; canvas.style.height = H + 'px';
    canvas.width = Math.round(W * dpr); canvas.height = Math.round(H * dpr);
  }
  function sx(x) { return W / 2 + (x - view.cx) * view.scale; }
  function sy(y) { return H / 2 - (y - view.cy) * view.scale; }
  function frameAgent() {
    // The AGENT's history, future and predictions, with pad_m around (as render frames it).
    var lo = [Infinity, Infinity], hi = [-Infinity, -Infinity];
    function add(xy, from, to) {
      for (var i = from; i < to; i++) {
        var x = xy[2 * i], y = xy[2 * i + 1];
        if (x !== x || y !== y) { continue; }
        lo[0] = Math.min(lo[0], x); lo[1] = Math.min(lo[1], y);
        hi[0] = Math.max(hi[0], x); hi[1] = Math.max(hi[1], y);
      }
    }
    if (nA) { add(A.xy, A.offsets[0], A.offsets[1]); }
    add(D.future, 0, nFut);
    for (var m = 0; m < K; m++) { add(P.trajectories[m], 0, P.trajectories[m].length / 2); }
    if (lo[0] === Infinity) { lo = [0, 0]; hi = [0, 0]; }
    var half = Math.max(hi[0] - lo[0], hi[1] - lo[1]) / 2 + S.pad_m;
    view.cx = (lo[0] + hi[0]) / 2; view.cy = (lo[1] + hi[1]) / 2;
    view.scale = Math.min(W, H) / (2 * half);
  }

  // ------------------------------------------------------------------ drawing
  var state = {
    t: Math.max(tObs - 1, 0), playing: false, timer: null,
    show: { lanes: true, edges: true, agents: true, truth: true, predictions: true }
  };
  var drawn = null;

  function polyline(xy, from, to) {
    ctx.beginPath();
    for (var i = from; i < to; i++) {
      var X = sx(xy[2 * i]), Y = sy(xy[2 * i + 1]);
      if (i === from) { ctx.moveTo(X, Y); } else { ctx.lineTo(X, Y); }
    }
    ctx.stroke();
  }
  function dot(x, y, r, fill, ring) {
    ctx.beginPath();
    ctx.arc(sx(x), sy(y), r, 0, 2 * Math.PI);
    if (fill) { ctx.fillStyle = fill; ctx.fill(); }
    if (ring) { ctx.strokeStyle = ring; ctx.stroke(); }
  }

  function drawLanes(log) {
    ctx.lineWidth = 1;
    ctx.setLineDash([]);
    [0, 1].forEach(function (inter) {
      var colour = inter ? S.intersection : S.lane;
      ctx.strokeStyle = colour; ctx.fillStyle = colour;
      ctx.beginPath();
      for (var l = 0; l < nL; l++) {
        if (L.intersection[l] !== inter) { continue; }
        for (var i = L.offsets[l]; i < L.offsets[l + 1]; i++) {
          var X = sx(L.xy[2 * i]), Y = sy(L.xy[2 * i + 1]);
          if (i === L.offsets[l]) { ctx.moveTo(X, Y); } else { ctx.lineTo(X, Y); }
        }
      }
      ctx.stroke();
      // One direction arrow per lane, on its middle segment (as render draws it).
      ctx.beginPath();
      for (l = 0; l < nL; l++) {
        if (L.intersection[l] !== inter) { continue; }
        var n = L.offsets[l + 1] - L.offsets[l];
        if (n < 2) { continue; }
        var a = L.offsets[l] + Math.floor((n - 1) / 2);
        var x0 = sx(L.xy[2 * a]), y0 = sy(L.xy[2 * a + 1]);
        var x1 = sx(L.xy[2 * a + 2]), y1 = sy(L.xy[2 * a + 3]);
        var dx = x1 - x0, dy = y1 - y0, len = Math.hypot(dx, dy);
        if (len < 1e-9) { continue; }
        dx /= len; dy /= len;
        var mx = (x0 + x1) / 2, my = (y0 + y1) / 2, h = 5;
        ctx.moveTo(mx + dx * h, my + dy * h);
        ctx.lineTo(mx - dx * h - dy * h * 0.6, my - dy * h + dx * h * 0.6);
        ctx.lineTo(mx - dx * h + dy * h * 0.6, my - dy * h - dx * h * 0.6);
        ctx.closePath();
      }
      ctx.fill();
    });
    log.lanes = nL;
  }

  function stepWindow(t) {
    var first = Math.floor(t / split) * split;
    return [first, Math.min(first + split, tObs) - 1];
  }

  function drawEdges(t, log) {
    var win = stepWindow(t);
    ctx.strokeStyle = S.edge;
    ctx.lineWidth = 0.8;
    for (var pass = 0; pass < 2; pass++) { // the step's other frames first, fainter
      ctx.globalAlpha = pass ? 0.45 : 0.16;
      ctx.setLineDash(pass ? [] : [3, 3]);
      ctx.beginPath();
      for (var f = win[0]; f <= win[1]; f++) {
        if ((f === t) !== (pass === 1)) { continue; }
        segments(f).forEach(function (s) {
          ctx.moveTo(sx(s.x1), sy(s.y1)); ctx.lineTo(sx(s.x2), sy(s.y2));
          log.edges.push({ frame: s.frame, current: s.frame === t, src: s.src, dst: s.dst,
                           x1: s.x1, y1: s.y1, x2: s.x2, y2: s.y2 });
        });
      }
      ctx.stroke();
    }
    ctx.globalAlpha = 1;
    ctx.setLineDash([]);
  }

  function drawTracks(t, future, log) {
    KIND_ORDER.forEach(function (kind) {
      for (var k = 0; k < nA; k++) {
        if (A.kind[k] !== kind) { continue; }
        var lo = A.offsets[k], hi = lo;
        while (hi < A.offsets[k + 1] && A.frame[hi] <= t) { hi++; }
        if (hi === lo) { continue; } // not seen yet
        var seen = !future && A.frame[hi - 1] === t;
        var style = kindOf(k);
        ctx.globalAlpha = seen || (future && k === 0) ? 1 : 0.35;
        ctx.strokeStyle = style.colour;
        ctx.lineWidth = style.width;
        polyline(A.xy, lo, hi);
        log.tracks.push({ agent: k, kind: style.label, points: hi - lo, seen: seen });
      }
    });
    ctx.globalAlpha = 1;
  }

  function drawTruth(t, log) {
    var last = A.offsets[1] - 1, pts = [A.xy[2 * last], A.xy[2 * last + 1]].concat(D.future);
    ctx.strokeStyle = S.truth;
    ctx.lineWidth = 1.6;
    ctx.globalAlpha = 0.7;
    ctx.setLineDash([6, 4]);
    polyline(pts, 0, nFut + 1);
    ctx.setLineDash([]);
    ctx.globalAlpha = 1;
    if (t >= tObs) {
      ctx.lineWidth = 2;
      polyline(pts, 0, t - tObs + 2);
    }
    log.truth = D.future.slice();
  }

  function drawPredictions(t, log) {
    var order = [];
    for (var m = 0; m < K; m++) { order.push(m); }
    order.sort(function (a, b) { return P.probabilities[a] - P.probabilities[b]; });
    var last = A.offsets[1] - 1, ox = A.xy[2 * last], oy = A.xy[2 * last + 1], j = t - tObs;
    order.forEach(function (m) { // the most probable on top
      var xy = P.trajectories[m], n = xy.length / 2, p = P.probabilities[m];
      ctx.strokeStyle = P.colours[m];
      ctx.lineWidth = 1.2 + 3 * p;
      ctx.beginPath();
      ctx.moveTo(sx(ox), sy(oy));
      for (var i = 0; i < n; i++) { ctx.lineTo(sx(xy[2 * i]), sy(xy[2 * i + 1])); }
      ctx.stroke();
      ctx.lineWidth = 1;
      dot(xy[2 * n - 2], xy[2 * n - 1], 3.5, P.colours[m], '#fff');
      if (j >= 0 && j < n) { dot(xy[2 * j], xy[2 * j + 1], 4, P.colours[m], '#000'); }
      log.predictions.push({ mode: m, probability: p, xy: xy.slice() });
    });
    // Each endpoint's probability, the most probable first; one within 12 px of another is left out.
    ctx.font = '11px system-ui, sans-serif';
    ctx.fillStyle = '#222';
    var placed = [];
    order.slice().reverse().forEach(function (m) {
      var xy = P.trajectories[m], n = xy.length / 2;
      var lx = sx(xy[2 * n - 2]) + 6, ly = sy(xy[2 * n - 1]) + 4;
      if (placed.every(function (q) { return Math.hypot(q[0] - lx, q[1] - ly) >= 12; })) {
        ctx.fillText(P.probabilities[m].toFixed(2), lx, ly);
        placed.push([lx, ly]);
      }
    });
  }

  function drawMarkers(t, log) {
    ctx.lineWidth = 0.8;
    KIND_ORDER.forEach(function (kind) {
      for (var k = 0; k < nA; k++) {
        if (A.kind[k] !== kind) { continue; }
        var style = kindOf(k), x, y, isFuture = t >= tObs;
        if (isFuture) {
          if (k !== 0) { continue; } // only the AGENT has a ground truth past the observation
          x = D.future[2 * (t - tObs)]; y = D.future[2 * (t - tObs) + 1];
        } else {
          x = px(t, k); y = py(t, k);
          if (x !== x) { continue; } // not observed at t
        }
        if (k === 0) { // the AGENT: a halo
          ctx.globalAlpha = 0.3;
          dot(x, y, 10, style.colour, null);
          ctx.globalAlpha = 1;
        }
        dot(x, y, 2 + style.width, style.colour, '#000');
        log.agents.push({ agent: k, kind: style.label, track: A.track[k], x: x, y: y,
                          future: isFuture });
      }
    });
  }

  function draw() {
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.fillStyle = '#fff';
    ctx.fillRect(0, 0, W, H);
    var t = state.t, future = t >= tObs, obsT = Math.min(t, tObs - 1);
    var log = { t: t, lanes: 0, edges: [], tracks: [], agents: [], truth: [], predictions: [] };
    if (state.show.lanes) { drawLanes(log); }
    if (state.show.edges && !future) { drawEdges(t, log); }
    if (state.show.agents) { drawTracks(obsT, future, log); }
    if (state.show.truth && nFut) { drawTruth(t, log); }
    if (state.show.predictions && P) { drawPredictions(t, log); }
    if (state.show.agents) { drawMarkers(t, log); }
    drawn = log;
  }
  var pending = false;
  function redrawSoon() {
    if (pending) { return; }
    pending = true;
    window.requestAnimationFrame(function () { pending = false; draw(); });
  }

  // ------------------------------------------------------------------ panel
  function el(tag, text, cls) {
    var e = document.createElement(tag);
    if (text !== undefined && text !== null) { e.textContent = text; }
    if (cls) { e.className = cls; }
    return e;
  }
  function num(x, digits) { return x === null || x === undefined ? '—' : x.toFixed(digits); }
  function timeOf(t) {
    if (t < tObs) { return D.time.obs_s[t]; }
    return D.time.obs_s[tObs - 1] + (t - tObs + 1) * D.time.dt_s;
  }
  var slider = document.getElementById('step'), clock = document.getElementById('clock');
  var graph = document.getElementById('graph'), playButton = document.getElementById('play');

  function updateClock() {
    var t = state.t;
    slider.value = String(t);
    var where = t < tObs ? 'frame ' + (t + 1) + ' of ' + tObs + ' observed'
      : 'future step ' + (t - tObs + 1) + ' of ' + nFut + ' (ground truth)';
    clock.textContent = 't = ' + timeOf(t).toFixed(2) + ' s · ' + where;
    if (t < tObs) {
      var win = stepWindow(t), n = 0;
      for (var f = win[0]; f <= win[1]; f++) { n += E.offsets[f + 1] - E.offsets[f]; }
      graph.textContent = (E.offsets[t + 1] - E.offsets[t]) + ' edges at this frame; ' +
        'temporal-graph step ' + (Math.floor(t / split) + 1) + ' of ' + Math.ceil(tObs / split) +
        ' (frames ' + (win[0] + 1) + '–' + (win[1] + 1) + '): ' + n + ' edges';
    } else {
      graph.textContent = 'no graph past the observed frames';
    }
  }

  function fillRows(table, rows) {
    var body = table.tBodies[0];
    rows.forEach(function (r) {
      var tr = el('tr');
      tr.appendChild(el('th', r[0]));
      tr.appendChild(el('td', r[1]));
      body.appendChild(tr);
    });
    table.closest('section').hidden = rows.length === 0;
  }

  function legend() {
    var list = document.getElementById('legend-list');
    function item(colour, text, dash) {
      var li = el('li'), sw = el('span', null, dash ? 'swatch dash' : 'swatch');
      sw.style.background = colour; sw.style.borderColor = colour;
      li.appendChild(sw); li.appendChild(el('span', text)); list.appendChild(li);
    }
    var present = {};
    A.kind.forEach(function (k) { present[k] = true; });
    [0, 1, 2].forEach(function (k) {
      if (present[k]) { item(S.kinds[String(k)].colour, S.kinds[String(k)].label); }
    });
    item(S.lane, 'lane (arrow: direction)');
    item(S.intersection, 'intersection lane');
    item(S.edge, 'edges at this frame');
    item(S.edge, 'edges of its temporal-graph step', true);
    if (nFut) { item(S.truth, 'AGENT ground truth', true); }
    if (P) { item(P.colours[K - 1], K + ' predictions (end: probability)'); }
  }

  function predictionPanel() {
    if (!P) {
      document.querySelector('[data-layer="predictions"]').closest('label').hidden = true;
      return;
    }
    document.getElementById('prediction').hidden = false;
    document.getElementById('model').textContent = P.model;
    var order = [], m;
    for (m = 0; m < K; m++) { order.push(m); }
    order.sort(function (a, b) { return P.probabilities[b] - P.probabilities[a]; });
    var body = document.getElementById('modes').tBodies[0];
    order.forEach(function (m) {
      var xy = P.trajectories[m], n = xy.length / 2, tr = el('tr');
      var sw = el('span', null, 'swatch'); sw.style.background = P.colours[m];
      var c = el('td'); c.appendChild(sw); tr.appendChild(c);
      tr.appendChild(el('td', String(m)));
      tr.appendChild(el('td', P.probabilities[m].toFixed(3), 'n'));
      var fde = null;
      if (nFut === n) {
        fde = Math.hypot(xy[2 * n - 2] - D.future[2 * n - 2], xy[2 * n - 1] - D.future[2 * n - 1]);
      }
      tr.appendChild(el('td', num(fde, 2), 'n'));
      body.appendChild(tr);
    });
    var names = Object.keys(P.metrics), metrics = document.getElementById('metrics');
    if (!names.length) { metrics.hidden = true; return; }
    var keys = [['minADE', 'minADE₆'], ['minFDE', 'minFDE₆'], ['MR', 'MR₆']];
    var head = el('tr'); head.appendChild(el('th', 'this scene'));
    keys.forEach(function (k) { head.appendChild(el('th', k[1], 'n')); });
    metrics.tHead.appendChild(head);
    names.forEach(function (name) {
      var tr = el('tr'); tr.appendChild(el('th', name));
      keys.forEach(function (k) { tr.appendChild(el('td', num(P.metrics[name][k[0]], 3), 'n')); });
      metrics.tBodies[0].appendChild(tr);
    });
    document.getElementById('rules').textContent = P.rules;
  }

  // ------------------------------------------------------------------ controls
  function setStep(t) {
    state.t = Math.max(0, Math.min(tAll - 1, Math.round(Number(t))));
    draw();
    updateClock();
    return state.t;
  }
  function pause() {
    if (state.timer !== null) { window.clearInterval(state.timer); }
    state.timer = null; state.playing = false;
    playButton.textContent = '▶'; playButton.setAttribute('aria-label', 'play');
  }
  function play() {
    if (state.playing) { return; }
    if (state.t >= tAll - 1) { setStep(0); }
    state.playing = true;
    playButton.textContent = '❚❚'; playButton.setAttribute('aria-label', 'pause');
    state.timer = window.setInterval(function () {
      if (state.t >= tAll - 1) { pause(); return; }
      setStep(state.t + 1);
    }, Math.max(20, 1000 * D.time.dt_s));
  }
  function showLayer(layer, on) {
    var box = document.querySelector('[data-layer="' + layer + '"]');
    if (!box || !(layer in state.show)) { throw new Error('no layer ' + layer); }
    box.checked = Boolean(on);
    state.show[layer] = Boolean(on);
    draw();
  }

  slider.max = String(tAll - 1);
  slider.addEventListener('input', function () { pause(); setStep(slider.value); });
  playButton.addEventListener('click', function () { if (state.playing) { pause(); } else { play(); } });
  document.querySelectorAll('[data-layer]').forEach(function (box) {
    box.addEventListener('change', function () { showLayer(box.getAttribute('data-layer'), box.checked); });
  });
  if (!nFut) { document.querySelector('[data-layer="truth"]').closest('label').hidden = true; }
  document.addEventListener('keydown', function (e) {
    var tag = e.target && e.target.tagName;
    if (e.key === ' ' && tag !== 'BUTTON' && tag !== 'INPUT') {
      e.preventDefault();
      if (state.playing) { pause(); } else { play(); }
    } else if (e.target !== slider && (e.key === 'ArrowRight' || e.key === 'ArrowLeft')) {
      e.preventDefault(); pause(); setStep(state.t + (e.key === 'ArrowRight' ? 1 : -1));
    } else if (e.target !== slider && (e.key === 'Home' || e.key === 'End')) {
      e.preventDefault(); pause(); setStep(e.key === 'Home' ? 0 : tAll - 1);
    }
  });
  var drag = null;
  canvas.addEventListener('pointerdown', function (e) {
    drag = { x: e.clientX, y: e.clientY, cx: view.cx, cy: view.cy };
    canvas.setPointerCapture(e.pointerId);
    canvas.classList.add('dragging');
  });
  canvas.addEventListener('pointermove', function (e) {
    if (!drag) { return; }
    view.cx = drag.cx - (e.clientX - drag.x) / view.scale;
    view.cy = drag.cy + (e.clientY - drag.y) / view.scale;
    redrawSoon();
  });
  function endDrag() { drag = null; canvas.classList.remove('dragging'); }
  canvas.addEventListener('pointerup', endDrag);
  canvas.addEventListener('pointercancel', endDrag);
  canvas.addEventListener('wheel', function (e) {
    e.preventDefault();
    var r = canvas.getBoundingClientRect(), mx = e.clientX - r.left - W / 2, my = e.clientY - r.top - H / 2;
    var wx = view.cx + mx / view.scale, wy = view.cy - my / view.scale;
    view.scale *= Math.exp(-e.deltaY * 0.0015);
    view.cx = wx - mx / view.scale; view.cy = wy + my / view.scale;
    redrawSoon();
  }, { passive: false });
  canvas.addEventListener('dblclick', function () { frameAgent(); draw(); });
  window.addEventListener('resize', function () { resize(); draw(); });

  // ------------------------------------------------------------------ start
  document.getElementById('title').textContent = D.title;
  var nav = document.getElementById('links');
  D.links.forEach(function (link) { var a = el('a', link[0]); a.href = link[1]; nav.appendChild(a); });
  fillRows(document.getElementById('facts'), D.facts);
  fillRows(document.getElementById('slices'), D.slices);
  legend();
  predictionPanel();
  resize();
  frameAgent();
  setStep(state.t);

  window.ftgnExplorer = {
    data: D,
    steps: function () { return tAll; },
    observedSteps: function () { return tObs; },
    step: function () { return state.t; },
    setStep: function (t) { pause(); return setStep(t); },
    show: showLayer,
    shown: function () { return JSON.parse(JSON.stringify(state.show)); },
    drawn: function () { return drawn; },
    view: function () { return { cx: view.cx, cy: view.cy, scale: view.scale, width: W, height: H }; },
    toScreen: function (x, y) { return [sx(x), sy(y)]; },
    play: play,
    pause: pause,
    playing: function () { return state.playing; },
    firstDrawMs: performance.now()
  };
  document.documentElement.setAttribute('data-ready', '1');
}());
