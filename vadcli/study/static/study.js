// vad study: the participant's page. Talks to /p/TOKEN/... with JSON; every POST carries the CSRF header.
"use strict";
(function () {
  const base = window.location.pathname.replace(/\/+$/, "");
  const csrf = document.body.dataset.csrf;
  const labelMode = document.body.dataset.labelMode;
  const $ = (id) => document.getElementById(id);
  const stages = ["loading", "consent", "instructions", "label", "waiting", "evaluate", "done", "failed"];
  let state = null;
  let shownAt = performance.now();
  let busy = false;
  let mappedText = "";

  function showError(message) {
    const box = $("error");
    box.textContent = message || "";
    box.hidden = !message;
  }

  async function api(path, body) {
    const response = await fetch(base + path, {
      method: body === undefined ? "GET" : "POST",
      headers: body === undefined ? {} : { "Content-Type": "application/json", "X-Study-Csrf": csrf },
      body: body === undefined ? undefined : JSON.stringify(body),
      credentials: "same-origin",
      cache: "no-store",
    });
    const data = await response.json().catch(() => ({ error: "the server sent no answer" }));
    if (!response.ok) throw new Error(data.error || "request failed (" + response.status + ")");
    return data;
  }

  // ------------------------------------------------------------------ the page's own drawers
  // Python's round(): halves go to the even neighbour (2.5 -> 2), as the server's drawer rounds widths.
  function pyRound(value) {
    const floor = Math.floor(value), rest = value - floor;
    if (rest > 0.5) return floor + 1;
    if (rest < 0.5) return floor;
    return floor % 2 === 0 ? floor : floor + 1;
  }
  function rgb(c) { return "rgb(" + c[0] + "," + c[1] + "," + c[2] + ")"; }
  // Pillow's shapes cover the pixels from x0 to x1 inclusive: half a pixel more on each side than the
  // canvas's, whose coordinates are also moved by half a pixel (drawVacuumBot's transform).
  function ellipse(ctx, x0, y0, x1, y1, colour) {
    ctx.fillStyle = colour;
    ctx.beginPath();
    ctx.ellipse((x0 + x1) / 2, (y0 + y1) / 2, Math.max(0, (x1 - x0) / 2) + 0.5, Math.max(0, (y1 - y0) / 2) + 0.5, 0, 0, 2 * Math.PI);
    ctx.fill();
  }
  function rect(ctx, x0, y0, x1, y1, colour) {
    ctx.fillStyle = colour;
    ctx.fillRect(x0 - 0.5, y0 - 0.5, x1 - x0 + 1, y1 - y0 + 1);
  }
  function roundedRect(ctx, x0, y0, x1, y1, radius, colour) {
    x0 -= 0.5; y0 -= 0.5; x1 += 0.5; y1 += 0.5;
    const r = Math.max(0, Math.min(radius, (x1 - x0) / 2, (y1 - y0) / 2));
    ctx.fillStyle = colour;
    ctx.beginPath();
    ctx.moveTo(x0 + r, y0);
    ctx.arcTo(x1, y0, x1, y1, r); ctx.arcTo(x1, y1, x0, y1, r);
    ctx.arcTo(x0, y1, x0, y0, r); ctx.arcTo(x0, y0, x1, y0, r);
    ctx.closePath();
    ctx.fill();
  }
  // Pillow's lines of an even width lie half a pixel further right and down than the odd ones.
  function polyline(ctx, points, colour, width) {
    const shift = width % 2 === 0 ? 0.5 : 0;
    ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.lineCap = "butt"; ctx.lineJoin = "round";
    ctx.beginPath();
    points.forEach((p, i) => {
      if (i === 0) ctx.moveTo(p[0] + shift, p[1] + shift); else ctx.lineTo(p[0] + shift, p[1] + shift);
    });
    ctx.stroke();
  }

  // VacuumBot's frame `index` from the server's scene (vadcli/study/page_scene.py); mirrors _draw_scene
  // in vadcli/render/vacuumbot.py: the same layout, sizes and colours, drawn at its supersampled scale.
  function drawVacuumBot(ctx, scene, index) {
    const g = scene.geometry, c = scene.colours, ss = g.supersample;
    const width = scene.width * ss, height = scene.height * ss;
    const band = Math.max(16, pyRound(scene.height * g.band_share)) * ss;
    const floor = height - Math.max(8, pyRound(scene.height * 0.08)) * ss;
    const x0 = scene.view[0], x1 = scene.view[1];
    const s = Math.min(width / (x1 - x0), (floor - band) / g.view_height);
    const left = (width - (x1 - x0) * s) / 2 - x0 * s;
    const point = (x, y) => [left + s * x, floor - s * y];
    ctx.setTransform(1 / ss, 0, 0, 1 / ss, 0.5 / ss, 0.5 / ss);
    rect(ctx, 0, 0, width, height, rgb(c.background));

    // Ground and floor line (Pillow's level line of width w covers w rows from floor - (w - 1) // 2).
    rect(ctx, 0, floor, width, height, rgb(c.ground));
    const floorWidth = Math.max(2, pyRound(2.5 * s)), floorTop = floor - Math.floor((floorWidth - 1) / 2);
    rect(ctx, 0, floorTop, width, floorTop + floorWidth - 1, rgb(c.floor));

    // Dust: a blob sitting on the floor with two specks beside it.
    const [cx, cy] = point(scene.dust_x, g.dust_radius * 0.8);
    const r = Math.max(3 * ss, g.dust_radius * s);
    ellipse(ctx, cx - r, cy - r * 0.8, cx + r, cy + r * 0.8, rgb(c.dust));
    [[-1.6, -0.1, 0.35], [1.5, -0.3, 0.28]].forEach(([dx, dy, rr]) => {
      ellipse(ctx, cx + dx * r - rr * r, cy - dy * r - rr * r, cx + dx * r + rr * r, cy - dy * r + rr * r, rgb(c.dust));
    });

    // Trace of the cart's centre so far (the waypoints before now, then where it is now).
    const t = scene.times[index], state = scene.states[index];
    const path = [];
    scene.waypoint_times.forEach((time, i) => {
      if (time < t) path.push(point(scene.waypoint_states[i][0], scene.waypoint_states[i][2] + g.cart_height / 2));
    });
    path.push(point(state[0], state[2] + g.cart_height / 2));
    if (path.length >= 2) polyline(ctx, path, rgb(c.trace), Math.max(2, pyRound(3 * s)));

    const x = state[0], theta = state[1], y = state[2];
    const wheelBase = Math.max(y, 0);

    // Shadow on the floor while airborne.
    if (y > 1) {
      const spread = Math.max(0.3, 1 - y / 300), half = g.cart_width / 2 * spread;
      const [sx0, sy0] = point(x - half, 0), [sx1] = point(x + half, 0);
      const thick = Math.max(2, 6 * spread * s);
      ellipse(ctx, sx0, sy0 - thick, sx1, sy0 + thick, rgb(c.shadow));
    }

    // Body.
    const [bx0, by0] = point(x - g.cart_width / 2, y + g.cart_height);
    const [bx1, by1] = point(x + g.cart_width / 2, y + g.body_clearance);
    const edge = Math.max(2, pyRound(2.5 * s));
    roundedRect(ctx, bx0, by0, bx1, by1, 18 * s, rgb(c.cart_edge));
    roundedRect(ctx, bx0 + edge, by0 + edge, bx1 - edge, by1 - edge, Math.max(1, 18 * s - edge), rgb(c.cart));
    const stripeTop = point(0, y + 58)[1], stripeBottom = point(0, y + 48)[1];
    rect(ctx, bx0 + edge, stripeTop, bx1 - edge, stripeBottom, rgb(c.stripe));

    // Wheels in front of the body.
    const wr = g.wheel_radius * s;
    [-1, 1].forEach((side) => {
      const [wx, wy] = point(x + side * g.wheel_offset, wheelBase + g.wheel_radius);
      ellipse(ctx, wx - wr, wy - wr, wx + wr, wy + wr, rgb(c.wheel));
      const hub = wr * 0.38;
      ellipse(ctx, wx - hub, wy - hub, wx + hub, wy + hub, rgb(c.hub));
    });

    // Telescoping arm: a thick sleeve from the pivot, a thinner rod out to the tip, a nozzle.
    const pivot = point(x, y + g.arm_pivot_height);
    const [tipX, tipY] = scene.tips[index];
    const tip = point(tipX, tipY);
    const extension = Math.hypot(tipX - x, tipY - (y + g.arm_pivot_height));
    const sleeve = Math.min(g.sleeve_length, extension);
    const sleeveEnd = point(x + sleeve * Math.cos(theta), y + g.arm_pivot_height - sleeve * Math.sin(theta));
    polyline(ctx, [pivot, tip], rgb(c.arm_inner), Math.max(2, pyRound(7 * s)));
    polyline(ctx, [pivot, sleeveEnd], rgb(c.arm), Math.max(3, pyRound(13 * s)));
    const nozzle = Math.max(2, 7 * s);
    ellipse(ctx, tip[0] - nozzle, tip[1] - nozzle, tip[0] + nozzle, tip[1] + nozzle, rgb(c.arm));
    const joint = Math.max(2, 9 * s);
    ellipse(ctx, pivot[0] - joint, pivot[1] - joint, pivot[0] + joint, pivot[1] + joint, rgb(c.joint));

    // The caption band with the time on its right (vadcli.render.common.draw_caption_band).
    rect(ctx, 0, 0, width, band, rgb(c.band));
    ctx.font = Math.max(8, pyRound(band * 0.55)) + "px sans-serif";
    ctx.textBaseline = "middle";
    const label = "t = " + t.toFixed(2).padStart(5, " ") + " s";
    ctx.fillStyle = rgb(c.band_text);
    ctx.fillText(label, width - band * 0.35 - ctx.measureText(label).width, band / 2);
    ctx.setTransform(1, 0, 0, 1, 0, 0);
  }
  const pageDrawers = { vacuumbot: drawVacuumBot };

  // ------------------------------------------------------------------ the motion player (canvas)
  // A robot the page draws itself (meta.scene) needs only the JSON; any other is a PNG sheet of frames.
  const motions = new Map();
  function loadMotion(uid) {
    if (!uid) return null;
    if (!motions.has(uid)) {
      const promise = api("/motion/" + uid + ".json").then((meta) => {
        if (meta.scene && pageDrawers[meta.scene.drawer]) return { meta: meta, image: null, scene: meta.scene };
        if (!meta.drawn) return { meta: meta, image: null };
        return new Promise((resolve, reject) => {
          const image = new Image();
          image.onload = () => resolve({ meta: meta, image: image });
          image.onerror = () => reject(new Error("the motion could not be loaded"));
          image.src = base + "/motion/" + uid + ".png";
        });
      });
      promise.catch(() => motions.delete(uid));
      motions.set(uid, promise);
    }
    return motions.get(uid);
  }

  const player = {
    canvas: $("motion"), motion: null, uid: null, start: 0, speed: 1, frame: -1, raf: 0,
    async show(uid) {
      if (this.uid === uid) { if (this.motion) this.replay(); return; }
      this.uid = uid;
      this.motion = null;
      cancelAnimationFrame(this.raf);
      this.canvas.dataset.frame = "-1";
      this.canvas.dataset.uid = uid;
      const motion = await loadMotion(uid);
      if (this.uid !== uid) return;
      this.motion = motion;
      this.canvas.width = motion.meta.width;
      this.canvas.height = motion.meta.height;
      this.replay();
    },
    replay() {
      this.start = performance.now();
      this.frame = -1;
      cancelAnimationFrame(this.raf);
      this.raf = requestAnimationFrame(() => this.tick());
    },
    tick() {
      const m = this.motion;
      if (!m) return;
      const meta = m.meta;
      const elapsed = (performance.now() - this.start) / 1000 * this.speed;
      const index = Math.min(meta.frames - 1, Math.floor(elapsed * meta.fps));
      if (index !== this.frame) { this.draw(index); this.frame = index; }
      this.canvas.dataset.frame = String(index);
      if (index < meta.frames - 1) this.raf = requestAnimationFrame(() => this.tick());
    },
    draw(index) {
      const ctx = this.canvas.getContext("2d");
      const meta = this.motion.meta;
      if (this.motion.scene) {
        pageDrawers[this.motion.scene.drawer](ctx, this.motion.scene, index);
        this.canvas.dataset.drawer = "page";
        return;
      }
      this.canvas.dataset.drawer = this.motion.image ? "sheet" : "none";
      if (!this.motion.image) {
        ctx.fillStyle = "#f4f1ea"; ctx.fillRect(0, 0, meta.width, meta.height);
        ctx.fillStyle = "#333"; ctx.fillText("no animation for this robot", 20, 40);
        return;
      }
      const column = index % meta.columns, row = Math.floor(index / meta.columns);
      ctx.drawImage(this.motion.image, column * meta.width, row * meta.height, meta.width, meta.height,
        0, 0, meta.width, meta.height);
    },
  };
  $("replay").addEventListener("click", () => player.replay());
  document.querySelectorAll("[data-speed]").forEach((button) => {
    button.addEventListener("click", () => {
      player.speed = parseFloat(button.dataset.speed);
      document.querySelectorAll("[data-speed]").forEach((b) => b.classList.toggle("on", b === button));
      player.replay();
    });
  });

  // ------------------------------------------------------------------ sliders and words
  const sliders = [0, 1, 2].map((i) => $("slider-" + i));
  function showSlider(i) { $("out-" + i).textContent = (+sliders[i].value).toFixed(2); }
  sliders.forEach((slider, i) => slider.addEventListener("input", () => {
    showSlider(i);
    if (mappedText) { mappedText = ""; $("mapped").textContent = "moved by hand: the numbers are your answer"; }
  }));
  function resetForm() {
    sliders.forEach((s, i) => { s.value = "0"; showSlider(i); });
    $("text").value = ""; $("mapped").textContent = ""; mappedText = "";
  }
  async function mapText() {
    const text = $("text").value.trim();
    if (!text) return;
    try {
      const found = await api("/text", { text: text });
      found.vad.forEach((v, i) => { sliders[i].value = String(v); showSlider(i); });
      mappedText = text;
      const shown = ["V", "A", "D"].map((name, i) => name + " " + found.vad[i].toFixed(2)).join(" · ");
      $("mapped").textContent = "“" + text + "” → " + shown + " (" + found.backend + "). Submit to accept it, or move a slider.";
      showError("");
    } catch (error) { showError(error.message); }
  }
  $("map-text").addEventListener("click", mapText);
  if (labelMode === "sliders") $("words").hidden = true;
  if (labelMode === "words") document.querySelectorAll(".slider input").forEach((s) => { s.disabled = true; });

  $("label-form").addEventListener("submit", async (event) => {
    event.preventDefault();
    if (busy || !state) return;
    if (labelMode === "words" && !mappedText) { showError("type a word or sentence and press ‘Show on sliders’ first"); return; }
    busy = true;
    try {
      if (state.stage === "instructions") {
        await fetchState(() => api("/practice", {}));
      } else if (state.stage === "label") {
        const body = { item: state.item, seconds: (performance.now() - shownAt) / 1000 };
        if (mappedText) body.text = mappedText; else body.vad = sliders.map((s) => parseFloat(s.value));
        await fetchState(async () => (await api("/label", body)).state);
        $("saved").textContent = "saved";
      }
      showError("");
    } catch (error) { showError(error.message); }
    busy = false;
  });

  // ------------------------------------------------------------------ evaluation questions
  let picked = [];
  function renderQuestion(q) {
    $("question-prompt").textContent = q.prompt;
    const likert = $("likert"), choices = $("choices");
    likert.innerHTML = ""; choices.innerHTML = ""; picked = [];
    likert.hidden = q.kind !== "likert"; choices.hidden = q.kind !== "choose";
    $("choice-submit").hidden = q.kind !== "choose";
    if (q.kind === "likert") {
      for (let r = 1; r <= 7; r++) {
        const button = document.createElement("button");
        button.type = "button"; button.dataset.rating = String(r);
        button.innerHTML = "<b>" + r + "</b><small>" + (r === 1 ? "clearly " + q.low : r === 4 ? "equal / unsure" : r === 7 ? "clearly " + q.high : "&nbsp;") + "</small>";
        button.addEventListener("click", () => answer({ key: q.key, rating: r }));
        likert.appendChild(button);
      }
    } else {
      q.emotions.forEach((name, i) => {
        const button = document.createElement("button");
        button.type = "button"; button.dataset.emotion = name;
        button.innerHTML = "<b>" + (i + 1) + "</b> " + name;
        button.addEventListener("click", () => pick(q, name));
        choices.appendChild(button);
      });
      $("choice-submit").onclick = () => answer({ key: q.key, picked: picked.slice() });
    }
  }
  function pick(q, name) {
    const at = picked.indexOf(name);
    if (at >= 0) picked.splice(at, 1); else if (picked.length < q.picks) picked.push(name);
    document.querySelectorAll("#choices button").forEach((b) => {
      const rank = picked.indexOf(b.dataset.emotion);
      b.classList.toggle("on", rank >= 0);
      b.dataset.rank = rank >= 0 ? (rank === 0 ? "most" : "second") : "";
    });
    $("choice-submit").disabled = picked.length < q.picks;
  }
  async function answer(body) {
    if (busy) return;
    busy = true;
    body.seconds = (performance.now() - shownAt) / 1000;
    try { await fetchState(async () => (await api("/answer", body)).state); showError(""); } catch (error) { showError(error.message); }
    busy = false;
  }

  // ------------------------------------------------------------------ stages
  let polling = 0;
  let version = 0;
  // Every request that shows a state takes a number; a reply older than the last one shown is dropped
  // (a slow poll must not bring back the page the participant has just left).
  async function fetchState(request) {
    const mine = ++version;
    const next = await request();
    if (mine === version) render(next);
  }
  function render(next) {
    state = next;
    document.body.dataset.stage = next.stage;  // for tests and styling
    const stage = next.stage;
    stages.forEach((name) => { $("stage-" + name).hidden = name !== stage; });
    const card = $("motion-card");
    const motionStage = stage === "instructions" || stage === "label" || stage === "evaluate";
    card.hidden = !motionStage;
    $("label-form").hidden = !(stage === "instructions" || stage === "label");
    $("question").hidden = stage !== "evaluate";
    if (motionStage) $("stage-" + stage).appendChild(card);
    let progress = "";
    if (stage === "label") progress = "round " + next.round + " of " + next.rounds + " · motion " + next.position + " of " + next.total;
    if (stage === "evaluate") progress = "question " + next.position + " of " + next.total;
    $("progress").textContent = progress;
    if (stage === "instructions") { resetForm(); $("submit").textContent = "Done practising"; player.show(next.practice); shownAt = performance.now(); }
    if (stage === "label") {
      $("submit").textContent = "Submit";
      resetForm(); player.show(next.item.replace("-repeat", "")); shownAt = performance.now();
      if (next.next) loadMotion(next.next.replace("-repeat", ""));
    }
    if (stage === "evaluate") {
      player.show(next.question.motion); renderQuestion(next.question); shownAt = performance.now();
      if (next.next) loadMotion(next.next.motion);
    }
    if (stage === "done") {
      if (next.completion_code) { $("code").textContent = next.completion_code; $("code-line").hidden = false; }
      if (next.redirect) {
        $("redirect").href = next.redirect; $("redirect-line").hidden = false;
        setTimeout(() => { window.location.href = next.redirect; }, 3000);
      }
    }
    if (stage === "failed") $("failed-message").textContent = next.message;
    clearTimeout(polling);
    // While their round is prepared the server holds the request until it is ready (a long poll).
    if (stage === "waiting") polling = setTimeout(() => refresh(true), 0);
  }
  async function refresh(wait) {
    try { await fetchState(() => api(wait ? "/state?wait=1" : "/state")); }
    catch (error) { showError(error.message); polling = setTimeout(() => refresh(wait), 2000); }
  }

  $("consent-box").addEventListener("change", () => { $("consent-button").disabled = !$("consent-box").checked; });
  $("consent-button").addEventListener("click", async () => {
    try { await fetchState(() => api("/consent", { agree: true })); } catch (error) { showError(error.message); }
  });

  document.addEventListener("keydown", (event) => {
    if (!state) return;
    const typing = event.target && event.target.id === "text";
    if (typing) {
      if (event.key === "Enter") { event.preventDefault(); mapText(); }
      return;
    }
    const control = event.target && (event.target.tagName === "BUTTON" || event.target.tagName === "A");
    if (control && (event.key === "Enter" || event.key === " ")) return;  // the control's own action
    if (event.key === " ") { event.preventDefault(); player.replay(); return; }
    if (state.stage === "label" || state.stage === "instructions") {
      if (["1", "2", "3"].includes(event.key)) { event.preventDefault(); sliders[+event.key - 1].focus(); }
      if (event.key === "Enter") { event.preventDefault(); $("label-form").requestSubmit(); }
    }
    if (state.stage === "evaluate") {
      const q = state.question, n = parseInt(event.key, 10);
      if (q.kind === "likert" && n >= 1 && n <= 7) answer({ key: q.key, rating: n });
      if (q.kind === "choose" && n >= 1 && n <= q.emotions.length) pick(q, q.emotions[n - 1]);
      if (q.kind === "choose" && event.key === "Enter" && picked.length >= q.picks) $("choice-submit").click();
    }
  });
  refresh(false);
})();
