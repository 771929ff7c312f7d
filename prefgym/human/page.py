"""The participant's web page: one self-contained HTML document (plain JS, no build step).

It fetches ``state`` (relative to the session URL), shows the K options side by side (a clip
when the pool has one, else a feature table), and posts ``{"number", "answer"}`` to
``answer``. Best-of-K and weak comparisons are answered with buttons (or keys ``1``..``K``
and ``=``); rankings by dragging the cards into order (or the arrow buttons) and submitting.
When the server is unreachable it keeps retrying and carries on where the session stands.
"""

PAGE = r"""<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>Which do you prefer?</title>
<style>
  :root { --accent: #2563eb; --muted: #6b7280; --line: #e5e7eb; }
  * { box-sizing: border-box; }
  body { margin: 0; font: 16px/1.45 system-ui, -apple-system, "Segoe UI", sans-serif;
         color: #111827; background: #f9fafb; }
  main { max-width: 1100px; margin: 0 auto; padding: 24px; }
  header { display: flex; align-items: center; gap: 16px; margin-bottom: 8px; }
  #progress-text { color: var(--muted); white-space: nowrap; }
  .bar { flex: 1; height: 8px; background: var(--line); border-radius: 4px; overflow: hidden; }
  #progress-fill { height: 100%; width: 0; background: var(--accent); transition: width .3s; }
  h1 { font-size: 1.5rem; margin: 16px 0; }
  #hint { color: var(--muted); margin: -8px 0 16px; }
  #options { display: flex; gap: 16px; align-items: stretch; }
  .card { flex: 1 1 0; min-width: 0; background: #fff; border: 2px solid var(--line);
          border-radius: 12px; padding: 12px; display: flex; flex-direction: column; gap: 10px; }
  .card.dragging { opacity: .4; }
  .card.ranked { cursor: grab; }
  .label { font-weight: 600; font-size: 1.1rem; }
  .rank { color: var(--accent); }
  .clip { width: 100%; border-radius: 8px; background: #111827; min-height: 120px;
          object-fit: contain; }
  table { width: 100%; border-collapse: collapse; font-size: .9rem; }
  td { padding: 3px 4px; border-bottom: 1px solid var(--line); }
  td.value { text-align: right; font-variant-numeric: tabular-nums; width: 4.5em; }
  td.gauge { width: 40%; }
  .gauge span { display: block; height: 8px; border-radius: 4px; background: #93c5fd; }
  .gauge span.neg { background: #fca5a5; margin-left: auto; }
  button { font: inherit; padding: 10px 14px; border-radius: 8px; border: 1px solid var(--accent);
           background: var(--accent); color: #fff; cursor: pointer; }
  button.secondary { background: #fff; color: var(--accent); }
  button:disabled { opacity: .5; cursor: default; }
  .moves { display: flex; gap: 8px; }
  .moves button { flex: 1; padding: 6px; }
  #actions { display: flex; justify-content: center; gap: 12px; margin-top: 16px; }
  #status { min-height: 1.5em; margin-top: 12px; text-align: center; color: #b91c1c; }
  #done { text-align: center; padding: 64px 0; }
</style>
</head>
<body>
<main>
  <header>
    <span id="progress-text">Loading…</span>
    <div class="bar"><div id="progress-fill"></div></div>
  </header>
  <section id="ask" hidden>
    <h1 id="question"></h1>
    <p id="hint"></p>
    <div id="options"></div>
    <div id="actions"></div>
  </section>
  <section id="done" hidden>
    <h1>Thank you!</h1>
    <p>You answered every question. You can close this window.</p>
  </section>
  <p id="status" role="status"></p>
</main>
<script>
"use strict";
let current = null;
let busy = false;

const $ = (id) => document.getElementById(id);
const el = (tag, props = {}, children = []) => {
  const node = Object.assign(document.createElement(tag), props);
  for (const child of children) node.append(child);
  return node;
};

// One scale for every option of the question, so that a bar means the same in each card.
function featureTable(features, scale) {
  return el("table", {}, features.map(([name, value]) => {
    const width = (50 * Math.abs(value) / scale).toFixed(1) + "%";
    const bar = el("span", {className: value < 0 ? "neg" : ""});
    bar.style.width = width;
    return el("tr", {}, [el("td", {textContent: name}),
                         el("td", {className: "gauge"}, [bar]),
                         el("td", {className: "value", textContent: value.toFixed(2)})]);
  }));
}

function card(option, position, ranking, scale) {
  const node = el("div", {className: "card" + (ranking ? " ranked" : "")});
  node.dataset.position = position;
  node.append(el("div", {className: "label"}, [
    ranking ? el("span", {className: "rank"}) : "", `Option ${position + 1}`]));
  if (option.clip) {  // a clip that cannot be rendered falls back to the features
    const clip = el("img", {className: "clip", src: option.clip, draggable: false,
                            alt: `Clip of option ${position + 1}`});
    clip.onerror = () => clip.replaceWith(featureTable(option.features, scale));
    node.append(clip);
  } else {
    node.append(featureTable(option.features, scale));
  }
  return node;
}

function renumber() {
  [...$("options").children].forEach((node, place) => {
    node.querySelector(".rank").textContent = `#${place + 1} · `;
  });
}

function makeRankable(node) {
  node.draggable = true;
  node.addEventListener("dragstart", (event) => {
    node.classList.add("dragging");
    event.dataTransfer.effectAllowed = "move";
    event.dataTransfer.setData("text/plain", node.dataset.position);
  });
  node.addEventListener("dragend", () => node.classList.remove("dragging"));
  node.addEventListener("dragover", (event) => event.preventDefault());
  node.addEventListener("drop", (event) => {
    event.preventDefault();
    const moved = document.querySelector(
      `.card[data-position="${event.dataTransfer.getData("text/plain")}"]`);
    if (!moved || moved === node) return;
    const box = node.getBoundingClientRect();
    const after = event.clientX > box.left + box.width / 2;
    node.parentNode.insertBefore(moved, after ? node.nextSibling : node);
    renumber();
  });
  const move = (step) => {
    if (step < 0) node.previousElementSibling?.before(node);
    else node.nextElementSibling?.after(node);
    renumber();
  };
  const left = el("button", {className: "secondary move-left", textContent: "◀",
                             title: "Move left", onclick: () => move(-1)});
  const right = el("button", {className: "secondary move-right", textContent: "▶",
                              title: "Move right", onclick: () => move(1)});
  node.append(el("div", {className: "moves"}, [left, right]));
}

function render(state) {
  current = state;
  const answered = state.answered;
  $("progress-text").textContent = state.done
    ? `${state.total} of ${state.total} answered` : `Question ${state.number} of ${state.total}`;
  $("progress-fill").style.width = `${100 * answered / state.total}%`;
  $("ask").hidden = state.done;
  $("done").hidden = !state.done;
  if (state.done) return;
  $("question").textContent = state.question;
  $("hint").textContent = state.hint;
  const ranking = state.kind === "ranking";
  const options = $("options");
  const actions = $("actions");
  options.replaceChildren();
  actions.replaceChildren();
  const scale = Math.max(1e-9, ...state.options.flatMap(
    (option) => option.features.map(([, v]) => Math.abs(v))));
  state.options.forEach((option, position) => {
    const node = card(option, position, ranking, scale);
    if (ranking) makeRankable(node);
    else node.append(el("button", {textContent: `Option ${position + 1}`,
                                   className: "choose", onclick: once(() => send(position))}));
    options.append(node);
  });
  if (state.kind === "weak") {
    actions.append(el("button", {className: "secondary", textContent: "About equal",
                                 onclick: once(() => send("equal"))}));
  }
  if (ranking) {
    renumber();
    actions.append(el("button", {textContent: "Submit ranking", id: "submit-ranking",
      onclick: once(() => send([...options.children].map((n) => Number(n.dataset.position))))}));
  }
  if (state.skip) {
    actions.append(el("button", {className: "secondary", textContent: "Can't tell (skip)",
                                 onclick: once(() => send(null))}));
  }
}

// The second click of a double-click (detail 2) lands on the next question, drawn where the
// first one was: an answer to a question the person has not seen. So is a held-down key.
const once = (action) => (event) => { if (event.detail <= 1) action(); };

function setBusy(value) {
  busy = value;
  for (const button of document.querySelectorAll("button")) button.disabled = value;
}

async function refresh(keepStatus = false) {
  for (;;) {
    try {
      const response = await fetch("state", {cache: "no-store"});
      if (response.ok) {
        if (!keepStatus) $("status").textContent = "";
        render(await response.json());
        return;
      }
      $("status").textContent = `The session is not available (${response.status}).`;
      return;
    } catch (error) {
      $("status").textContent = "Connection lost — retrying…";
      await new Promise((resolve) => setTimeout(resolve, 1000));
    }
  }
}

async function send(answer) {
  if (busy || !current || current.done) return;
  setBusy(true);
  try {
    const response = await fetch("answer", {
      method: "POST", headers: {"Content-Type": "application/json"},
      body: JSON.stringify({number: current.number, answer: answer})});
    const body = await response.json().catch(() => ({}));
    if (response.ok) { $("status").textContent = ""; render(body); }
    else {
      $("status").textContent = response.status === 409  // answered in another window
        ? "That question was answered already (in another window?); here is the one waiting now."
        : body.error || `Error ${response.status}`;
      await refresh(true);  // the message stays beside the question now waiting
    }
  } catch (error) {
    await refresh();
  } finally {
    setBusy(false);
  }
}

document.addEventListener("keydown", (event) => {
  if (event.repeat || !current || current.done || current.kind === "ranking") return;
  if (event.key === "=" && current.kind === "weak") send("equal");
  const number = Number(event.key);
  if (Number.isInteger(number) && number >= 1 && number <= current.options.length) {
    send(number - 1);
  }
});

refresh();
</script>
</body>
</html>
"""
