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

  // ------------------------------------------------------------------ the motion player (canvas)
  const motions = new Map();
  function loadMotion(uid) {
    if (!uid) return null;
    if (!motions.has(uid)) {
      const promise = api("/motion/" + uid + ".json").then((meta) => {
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
