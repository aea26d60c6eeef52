// Drives the UI in Debian's headless Chromium over the DevTools protocol
// (no npm packages: a minimal WebSocket client below, on Node's http and
// crypto, so any Node from 12 on runs it). Opens the library, opens a take, plays it, selects a range on
// the timeline with the mouse, exports the range as BVH and as .glb on the
// canonical body and on the take's skeleton (reading the files Chromium
// saves), runs
// the query, checks that hits render, their previews play and the first
// exports both ways, compares a hit, finds the export skeleton kept over a
// reload, then opens the offline page of
// `browse --html`. Saves a screenshot at each step into --out. Any page
// error (uncaught exception, console error, failed load) fails the run.
//
//   node tests/web/browser_test.mjs \
//       --url http://127.0.0.1:PORT --out DIR [--offline FILE.html]
//       [--drop FILE.bvh [--drop-far 1]] [--chromium /usr/bin/chromium]
//       [--take ID]
import { spawn } from 'node:child_process';
import { randomBytes } from 'node:crypto';
import { get as httpGet } from 'node:http';
import { existsSync, mkdtempSync, mkdirSync, readFileSync, rmSync, statSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';

const args = {};
for (let i = 2; i < process.argv.length; i += 2) args[process.argv[i].replace(/^--/, '')] = process.argv[i + 1];
const chromiumPath = args.chromium || '/usr/bin/chromium';
const out = args.out || 'screenshots';
mkdirSync(out, { recursive: true });
const STEP_TIMEOUT_MS = Number(args.timeout || 30000);

function log(...m) { console.log('[browser]', ...m); }
function fail(message) { throw new Error(message); }

// ---- exported files --------------------------------------------------------
function readBvh(file) {
  const text = readFileSync(file, 'utf8');
  if (!text.startsWith('HIERARCHY')) fail(file + ' is not a BVH file');
  return {
    root: (text.match(/^ROOT (\S+)/m) || [])[1],
    joints: (text.match(/^\s*(ROOT|JOINT) /gm) || []).length,
    frames: Number((text.match(/^Frames:\s*(\d+)/m) || [])[1]),
    frameTime: Number((text.match(/^Frame Time:\s*([\d.eE+-]+)/m) || [])[1]),
    text,
  };
}

// A .glb's container and JSON chunk (glTF 2.0, 4.4): the scene's root node,
// the node count, and the animation's key count and frame time.
function readGlb(file) {
  const b = readFileSync(file);
  if (b.length < 20 || b.toString('latin1', 0, 4) !== 'glTF' || b.readUInt32LE(4) !== 2 || b.readUInt32LE(8) !== b.length)
    fail(file + ' is not a glTF 2.0 binary of its own length');
  if (b.toString('latin1', 16, 20) !== 'JSON') fail(file + ': the first chunk is not JSON');
  const doc = JSON.parse(b.toString('utf8', 20, 20 + b.readUInt32LE(12)));
  const input = doc.accessors[doc.animations[0].samplers[0].input];
  const fps = doc.asset.extras && doc.asset.extras.fps;
  if (!(fps > 0)) fail(file + ': asset.extras.fps is ' + fps);
  if (Math.abs(input.max[0] - (input.count - 1) / fps) > 1e-4) fail(file + ': ' + input.count + ' keys over ' + input.max[0] + ' s at ' + fps + ' fps');
  return { root: doc.nodes[doc.scenes[0].nodes[0]].name, joints: doc.nodes.length, frames: input.count, frameTime: 1 / fps };
}

// ---- Chromium and the protocol -------------------------------------------------
async function launch() {
  const profile = mkdtempSync(join(tmpdir(), 'mocapdb-chromium-'));
  const proc = spawn(chromiumPath, [
    '--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
    '--disable-background-networking', '--disable-component-update', '--disable-sync',
    '--disable-extensions', '--disable-default-apps', '--mute-audio', '--hide-scrollbars',
    '--allow-file-access-from-files', '--remote-debugging-port=0',
    '--user-data-dir=' + profile, 'about:blank',
  ], { stdio: ['ignore', 'ignore', 'pipe'] });
  const ws = await new Promise((resolve, reject) => {
    let err = '';
    const timer = setTimeout(() => reject(new Error('chromium did not start: ' + err)), 30000);
    proc.stderr.on('data', (d) => {
      err += d.toString();
      const m = err.match(/DevTools listening on (ws:\/\/\S+)/);
      if (m) { clearTimeout(timer); resolve(m[1]); }
    });
    proc.on('exit', (code) => reject(new Error('chromium exited (' + code + '): ' + err)));
  });
  return { proc, ws, profile };
}

// A WebSocket client for the DevTools endpoint (RFC 6455, text frames):
// enough for CDP on the loopback.
class MiniWebSocket {
  constructor(url) {
    this.onmessage = null;
    this.opened = new Promise((resolve, reject) => {
      const req = httpGet(url.replace(/^ws:/, 'http:'), {
        headers: { Connection: 'Upgrade', Upgrade: 'websocket', 'Sec-WebSocket-Version': '13',
                   'Sec-WebSocket-Key': randomBytes(16).toString('base64') } });
      req.on('upgrade', (res, socket, head) => {
        this.socket = socket;
        this.buffer = head;
        this.parts = [];
        socket.on('data', (d) => { this.buffer = Buffer.concat([this.buffer, d]); this.parse(); });
        resolve();
      });
      req.on('response', (res) => reject(new Error('no WebSocket upgrade: HTTP ' + res.statusCode)));
      req.on('error', reject);
    });
  }
  parse() {
    for (;;) {
      const b = this.buffer;
      if (b.length < 2) return;
      let len = b[1] & 0x7f, at = 2;
      if (len === 126) { if (b.length < 4) return; len = b.readUInt16BE(2); at = 4; }
      else if (len === 127) { if (b.length < 10) return; len = Number(b.readBigUInt64BE(2)); at = 10; }
      if (b.length < at + len) return;
      const fin = (b[0] & 0x80) !== 0, op = b[0] & 0x0f;
      const payload = b.subarray(at, at + len);
      this.buffer = b.subarray(at + len);
      if (op === 0x8) { this.socket.end(); return; }
      if (op === 0x9) { this.frame(0xA, payload); continue; }
      if (op === 0x1 || op === 0x0) {
        this.parts.push(Buffer.from(payload));
        if (fin) {
          const text = Buffer.concat(this.parts).toString('utf8');
          this.parts = [];
          if (this.onmessage) this.onmessage({ data: text });
        }
      }
    }
  }
  frame(op, payload) {
    const mask = randomBytes(4);
    const n = payload.length;
    const head = n < 126 ? Buffer.from([0x80 | op, 0x80 | n])
      : n < 65536 ? Buffer.from([0x80 | op, 0x80 | 126, n >> 8, n & 0xff])
      : Buffer.concat([Buffer.from([0x80 | op, 0x80 | 127]), (() => { const x = Buffer.alloc(8); x.writeBigUInt64BE(BigInt(n)); return x; })()]);
    const body = Buffer.alloc(n);
    for (let i = 0; i < n; ++i) body[i] = payload[i] ^ mask[i & 3];
    this.socket.write(Buffer.concat([head, mask, body]));
  }
  send(text) { this.frame(0x1, Buffer.from(text, 'utf8')); }
}

class Cdp {
  constructor(url) {
    this.ws = new MiniWebSocket(url);
    this.id = 0;
    this.pending = new Map();
    this.handlers = [];
    this.ws.onmessage = (e) => {
      const msg = JSON.parse(e.data);
      if (msg.id && this.pending.has(msg.id)) {
        const { resolve, reject } = this.pending.get(msg.id);
        this.pending.delete(msg.id);
        if (msg.error) reject(new Error(msg.error.message)); else resolve(msg.result);
      } else if (msg.method) {
        for (const h of this.handlers) h(msg);
      }
    };
  }
  open() { return this.ws.opened; }
  send(method, params, sessionId) {
    const id = ++this.id;
    this.ws.send(JSON.stringify({ id, method, params: params || {}, sessionId }));
    return new Promise((resolve, reject) => this.pending.set(id, { resolve, reject }));
  }
  on(fn) { this.handlers.push(fn); }
}

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

async function main() {
  const browser = await launch();
  const cdp = new Cdp(browser.ws);
  await cdp.open();
  const { targetId } = await cdp.send('Target.createTarget', { url: 'about:blank' });
  const { sessionId } = await cdp.send('Target.attachToTarget', { targetId, flatten: true });
  const page = (method, params) => cdp.send(method, params, sessionId);
  const problems = [];
  cdp.on((msg) => {
    if (msg.sessionId !== sessionId) return;
    if (msg.method === 'Runtime.exceptionThrown') {
      const d = msg.params.exceptionDetails;
      problems.push('uncaught: ' + (d.exception && d.exception.description || d.text) + ' at ' + d.url + ':' + d.lineNumber);
    } else if (msg.method === 'Runtime.consoleAPICalled' && (msg.params.type === 'error' || msg.params.type === 'assert')) {
      problems.push('console.' + msg.params.type + ': ' + msg.params.args.map((a) => a.value || a.description).join(' '));
    } else if (msg.method === 'Log.entryAdded' && msg.params.entry.level === 'error') {
      problems.push('log: ' + msg.params.entry.text + ' ' + (msg.params.entry.url || ''));
    }
  });
  await page('Runtime.enable');
  await page('Log.enable');
  await page('Page.enable');
  await page('Emulation.setDeviceMetricsOverride', { width: 1360, height: 900, deviceScaleFactor: 1, mobile: false });

  const evaluate = async (expression) => {
    const r = await page('Runtime.evaluate', { expression, returnByValue: true, awaitPromise: true });
    if (r.exceptionDetails) fail('evaluate failed: ' + expression + ': ' + r.exceptionDetails.text);
    return r.result.value;
  };
  const waitFor = async (what, expression, timeout) => {
    const deadline = Date.now() + (timeout || STEP_TIMEOUT_MS);
    for (;;) {
      const v = await evaluate(expression).catch(() => false);
      if (v) return v;
      if (Date.now() > deadline) {
        const st = await evaluate('JSON.stringify(window.mocapdbState || null)').catch(() => '?');
        fail('timed out waiting for ' + what + ' (state ' + String(st).slice(0, 600) + ')');
      }
      if (problems.length) fail('page errors while waiting for ' + what + ':\n  ' + problems.join('\n  '));
      await sleep(100);
    }
  };
  const navigate = async (url) => {
    await page('Page.navigate', { url });
    await waitFor('the page to load', 'document.readyState === "complete"');
  };
  const screenshot = async (name) => {
    // A figure a person reads must not be a broken one.
    const shown = await evaluate('document.body.innerText');
    const broken = /\b(NaN|undefined|null)\b/.exec(shown || '');
    if (broken) fail(name + ': the page shows "' + broken[0] + '": ' + shown.slice(Math.max(0, broken.index - 80), broken.index + 40));
    const metrics = await page('Page.getLayoutMetrics');
    const h = Math.min(4000, Math.ceil(metrics.cssContentSize.height));
    const shot = await page('Page.captureScreenshot', {
      format: 'png', captureBeyondViewport: true,
      clip: { x: 0, y: 0, width: 1360, height: Math.max(900, h), scale: 1 } });
    const file = join(out, name + '.png');
    writeFileSync(file, Buffer.from(shot.data, 'base64'));
    log('screenshot', file);
  };
  const center = async (selector) => {
    const r = await evaluate(`(() => { const e = document.querySelector(${JSON.stringify(selector)});
      if (!e) return null; e.scrollIntoView({ block: 'center' }); const b = e.getBoundingClientRect();
      return { x: b.left + b.width / 2, y: b.top + b.height / 2, w: b.width, left: b.left, top: b.top, h: b.height }; })()`);
    if (!r) fail('no element ' + selector);
    return r;
  };
  const mouse = (type, x, y, buttons) => page('Input.dispatchMouseEvent',
    { type, x, y, button: 'left', buttons: buttons === undefined ? 1 : buttons, clickCount: 1 });
  const click = async (selector) => {
    const c = await center(selector);
    await mouse('mouseMoved', c.x, c.y, 0);
    await mouse('mousePressed', c.x, c.y);
    await mouse('mouseReleased', c.x, c.y, 0);
  };

  try {
    // 1. The library: sessions and takes.
    await navigate(args.url + '/#/');
    await waitFor('the takes table', 'document.querySelectorAll("table.takes tbody tr[data-take]").length > 0');
    await waitFor('the ready status', 'document.querySelector("#status .dot.ok") !== null');
    const rows = await evaluate('document.querySelectorAll("table.takes tbody tr[data-take]").length');
    log('library rows', rows);
    await screenshot('01-library');
    // The name search narrows the list.
    const firstName = await evaluate('document.querySelector("table.takes tbody tr[data-take] td.name").textContent');
    await click('#search');
    await page('Input.insertText', { text: firstName });
    await waitFor('the search to narrow the list',
      `document.querySelectorAll("table.takes tbody tr[data-take]").length >= 1 &&
       [...document.querySelectorAll("table.takes tbody tr[data-take] td.name")].every(td => td.textContent.includes(${JSON.stringify(firstName)}))`);

    // 2. Open a take (the longest one when --take is not given).
    await navigate(args.url + '/#/');
    await waitFor('the unfiltered takes table', 'window.mocapdbState.view === "library" && ' +
      'document.querySelector("#search") && document.querySelector("#search").value === "" && ' +
      `document.querySelectorAll("table.takes tbody tr[data-take]").length === ${rows}`);
    const take = args.take || await evaluate(`(() => { let best = null, len = -1;
      for (const tr of document.querySelectorAll("table.takes tbody tr[data-take]")) {
        const s = parseFloat(tr.children[2].textContent); if (s > len) { len = s; best = tr.dataset.take; } }
      return best; })()`);
    await click(`tr[data-take="${take}"] td.name`);
    await waitFor('the take page', 'window.mocapdbState.view === "take" && document.body.dataset.ready === "1"');
    await waitFor('the key-frame strip', 'document.querySelectorAll("#strip .key").length > 0');
    // 3. Play.
    await click('#play');
    await waitFor('playback', 'window.mocapdbState.player.playing && window.mocapdbState.player.frame > 10');
    await screenshot('02-take-playing');
    await click('#play');  // pause
    await waitFor('pause', '!window.mocapdbState.player.playing');
    const paused = await evaluate('window.mocapdbState.player.frame');
    await click('#step-forward');
    await waitFor('a frame step', `window.mocapdbState.player.frame === ${paused + 1}`);
    // A key pose click seeks to it.
    await click('#strip .key:nth-child(2)');
    await waitFor('a seek to the second key-frame', 'document.querySelector("#strip .key:nth-child(2)").classList.contains("on")');

    // 4. Select 1-5 s on the timeline by dragging.
    const tl = await center('#timeline');
    const fps = await evaluate('window.mocapdbState.player.fps');
    const frames = await evaluate('window.mocapdbState.player.frames');
    const dur = (frames - 1) / fps;
    const xAt = (t) => tl.left + 14 + (tl.w - 28) * t / dur;
    const y = tl.top + tl.h / 2;
    const [t0, t1] = [Math.min(1, dur * 0.1), Math.min(5, dur * 0.9)];
    await mouse('mouseMoved', xAt(t0), y, 0);
    await mouse('mousePressed', xAt(t0), y);
    for (let i = 1; i <= 10; ++i) await mouse('mouseMoved', xAt(t0 + (t1 - t0) * i / 10), y);
    await mouse('mouseReleased', xAt(t1), y, 0);
    const sel = await waitFor('a selection', 'window.mocapdbState.selection');
    log('selection', sel);
    if (Math.abs(sel[0] - t0) > 0.1 || Math.abs(sel[1] - t1) > 0.1) fail('the selection is ' + sel + ', dragged ' + [t0, t1]);

    // 4b. Export the selection as BVH, on the canonical body and on the
    // take's own skeleton: the files Chromium saves are what a user gets.
    const downloads = join(out, 'downloads');
    await cdp.send('Browser.setDownloadBehavior', { behavior: 'allow', downloadPath: downloads });
    const exported = async (skeleton, button, span, format = 'bvh') => {
      // Empty, so a file of the same name is this export's, not renamed.
      rmSync(downloads, { recursive: true, force: true });
      mkdirSync(downloads, { recursive: true });
      await evaluate(`(() => { window.mocapdbState.lastExport = null; const s = document.querySelector("#export-skeleton");
        s.value = ${JSON.stringify(skeleton)}; s.dispatchEvent(new Event("change"));
        const f = document.querySelector("#export-format");
        f.value = ${JSON.stringify(format)}; f.dispatchEvent(new Event("change")); })()`);
      await click(button);
      const ex = await waitFor('the ' + skeleton + ' ' + format + ' export', 'window.mocapdbState.lastExport');
      const file = join(downloads, ex.file);
      const deadline = Date.now() + STEP_TIMEOUT_MS;
      while (!existsSync(file) || statSync(file).size !== ex.bytes) {
        if (Date.now() > deadline) fail('no download ' + file + ' of ' + ex.bytes + ' bytes (' + ex.path + ')');
        await sleep(100);
      }
      if (!ex.path.includes('/export.' + format) || !ex.file.endsWith('.' + format)) fail('a ' + format + ' export asked for ' + ex.path + ' as ' + ex.file);
      const { root, joints, frames, frameTime, text } = format === 'glb' ? readGlb(file) : readBvh(file);
      log('export', skeleton, ex.path, root, joints + ' joints', frames + ' frames');
      // The range's length, to a frame either side (its ends round to frames).
      const want = (span[1] - span[0]) / frameTime;
      if (!(Math.abs(frames - 1 - want) <= 1)) fail(ex.file + ' has ' + frames + ' frames for a ' + (span[1] - span[0]) + ' s range');
      return { ex, root, joints, text };
    };
    const canon = await exported('canonical', '#export-take', sel);
    if (!canon.ex.path.includes('canonical=true') || !canon.ex.file.endsWith('_canonical.bvh')) fail('the canonical export asked for ' + canon.ex.path);
    if (canon.root !== 'pelvis' || canon.joints !== 22) fail('the canonical export has root ' + canon.root + ' and ' + canon.joints + ' joints, not pelvis and 22');
    const own = await exported('take', '#export-take', sel);
    if (own.ex.path.includes('canonical') || own.root === 'pelvis') fail('the take-skeleton export is on the canonical body: ' + own.ex.path);
    // ... and as glTF binary (.glb), both ways: the same joints.
    const canonGlb = await exported('canonical', '#export-take', sel, 'glb');
    if (canonGlb.root !== 'pelvis' || canonGlb.joints !== 22) fail('the canonical .glb has root ' + canonGlb.root + ' and ' + canonGlb.joints + ' nodes');
    const ownGlb = await exported('take', '#export-take', sel, 'glb');
    if (ownGlb.root !== own.root || ownGlb.joints !== own.joints) fail('the take .glb has root ' + ownGlb.root + ' and ' + ownGlb.joints + ' nodes, the BVH ' + own.root + ' and ' + own.joints);
    // 4c. "onto…": a library take's skeleton by id (GET ?onto=), then a
    // character file given to the box (POSTed as the body): here the take's
    // own export, so both come out on its skeleton.
    await evaluate('document.querySelector("#export-onto").value = String(window.mocapdbState.take.id)');
    const ontoTake = await exported('onto', '#export-take', sel);
    if (!ontoTake.ex.path.includes('onto=') || ontoTake.root !== own.root || ontoTake.joints !== own.joints)
      fail('the onto-take export asked for ' + ontoTake.ex.path + ' and has root ' + ontoTake.root + ', ' + ontoTake.joints + ' joints');
    await evaluate(`window.mocapdbState.ontoFile = new File([${JSON.stringify(own.text)}], 'character.bvh')`);
    const ontoFile = await exported('onto', '#export-take', sel);
    if (ontoFile.ex.path.includes('onto=') || !ontoFile.ex.file.includes('_onto_character') || ontoFile.root !== own.root)
      fail('the onto-file export asked for ' + ontoFile.ex.path + ' (' + ontoFile.ex.file + '), root ' + ontoFile.root);
    await evaluate('window.mocapdbState.ontoFile = null; document.querySelector("#export-skeleton").value = "take"; document.querySelector("#export-skeleton").dispatchEvent(new Event("change"))');

    // 5. Query: hits render, their previews play.
    await click('#search-btn');
    await waitFor('hits', 'window.mocapdbState.hits.length > 0 && document.querySelectorAll("#hits .hit").length === window.mocapdbState.hits.length');
    await waitFor('previews loaded', 'window.mocapdbState.previews.length > 0 && window.mocapdbState.previews.every(p => p.loaded)');
    const before = await evaluate('window.mocapdbState.previews.map(p => p.frame)');
    await sleep(700);
    const after = await evaluate('window.mocapdbState.previews.map(p => p.frame)');
    if (!before.some((f, i) => f !== after[i])) fail('no hit preview is playing: frames ' + before + ' then ' + after);
    const hits = await evaluate('window.mocapdbState.hits');
    log('hits', hits.length, 'first', JSON.stringify(hits[0]));
    // Each card shows the match the hits are ordered by, never rising; the
    // far banner shows exactly when the result says far.
    const shown = await evaluate('[...document.querySelectorAll("#hits .hit .sub.match")].map(e => e.textContent)');
    if (shown.length !== hits.length) fail(shown.length + ' cards show a match, of ' + hits.length);
    const matches = shown.map((t) => Number((/^match (\S+) \(/.exec(t) || [])[1]));
    matches.forEach((m, i) => {
      if (!Number.isFinite(m)) fail('card ' + (i + 1) + ' shows no match: ' + shown[i]);
      if (i > 0 && m < matches[i - 1]) fail('card ' + (i + 1) + ' has match ' + m + ' below the one before, ' + matches[i - 1]);
    });
    const far = await evaluate('[window.mocapdbState.far, document.querySelector("#far") !== null]');
    if (far[0] !== far[1]) fail('the result says far ' + far[0] + ' but the banner is ' + (far[1] ? 'shown' : 'not shown'));
    if (args['drop-far'] && far[0]) fail('the range query (a cut of a library take) is said to be far');
    // A hit's BVH button follows the export skeleton select.
    const hitSpan = [hits[0].start_s, hits[0].end_s];
    const hitCanon = await exported('canonical', '#hits .hit .export-hit', hitSpan);
    if (!hitCanon.ex.path.includes('canonical=true') || hitCanon.root !== 'pelvis') fail('the hit exported on ' + hitCanon.root + ': ' + hitCanon.ex.path);
    const hitOwn = await exported('take', '#hits .hit .export-hit', hitSpan);
    if (hitOwn.root === 'pelvis') fail('the hit exported on the canonical body: ' + hitOwn.ex.path);
    const hitGlb = await exported('take', '#hits .hit .export-hit', hitSpan, 'glb');
    if (hitGlb.root !== hitOwn.root || hitGlb.joints !== hitOwn.joints) fail('the hit .glb has root ' + hitGlb.root + ', the BVH ' + hitOwn.root);
    await screenshot('03-query-hits');
    // 6. Compare the first hit side by side.
    await click('#hits .hit .compare-btn');
    await waitFor('the comparison to play', 'window.mocapdbState.compare && window.mocapdbState.compare.t > 0.3');
    await evaluate('window.scrollTo(0, 0)');
    await screenshot('04-compare');

    // 6b. The export skeleton is kept from page to page.
    await evaluate(`(() => { const s = document.querySelector("#export-skeleton");
      s.value = "canonical"; s.dispatchEvent(new Event("change")); window.beforeReload = true; })()`);
    await page('Page.reload');
    await waitFor('the take page again', '!window.beforeReload && window.mocapdbState.view === "take" && ' +
      'document.body.dataset.ready === "1" && document.querySelector("#export-skeleton")');
    const kept = await evaluate('document.querySelector("#export-skeleton").value');
    if (kept !== 'canonical') fail('the export skeleton came back as ' + kept + ' after a reload');
    const keptFormat = await evaluate('document.querySelector("#export-format").value');
    if (keptFormat !== 'glb') fail('the export format came back as ' + keptFormat + ' after a reload (the last export was .glb)');

    // 7. Drop a BVH file on the page: an upload query with its own player.
    if (args.drop) {
      const data = { items: [], files: [args.drop], dragOperationsMask: 1 };
      for (const type of ['dragEnter', 'dragOver', 'drop'])
        await page('Input.dispatchDragEvent', { type, x: 600, y: 400, data });
      await waitFor('the upload query', 'window.mocapdbState.view === "upload" && document.body.dataset.ready === "1"');
      await waitFor('its hits', 'window.mocapdbState.hits.length > 0 && window.mocapdbState.previews.every(p => p.loaded)');
      await waitFor('its clip playing', 'window.mocapdbState.player && window.mocapdbState.player.playing && window.mocapdbState.player.frame > 5');
      // --drop-far: the test set this kind of clip's far threshold below
      // any match: the banner must show.
      if (args['drop-far']) {
        await waitFor('the far banner', 'window.mocapdbState.far === true && document.querySelector("#far") !== null');
        const text = await evaluate('document.querySelector("#far").textContent');
        if (!text.startsWith('Nothing in the library is close')) fail('the far banner reads: ' + text);
        log('far banner', text);
      }
      await evaluate('window.scrollTo(0, 0)');
      await screenshot('05-dropped-bvh');
    }

    // 8. The offline page of browse --html.
    if (args.offline) {
      await navigate('file://' + args.offline);
      await waitFor('the offline take page', 'document.body.dataset.ready === "1" && document.querySelectorAll("#strip .key").length > 0');
      await waitFor('offline playback', 'window.mocapdbState.player.playing && window.mocapdbState.player.frame > 5');
      const title = await evaluate('document.querySelector("#title").textContent');
      if (!title) fail('the offline page has no title');
      await click('#strip .key:nth-child(3)');
      await waitFor('a seek on the offline page', 'document.querySelector("#strip .key:nth-child(3)").classList.contains("on")');
      await click('#play');
      await screenshot('06-offline-page');
    }
    if (problems.length) fail('page errors:\n  ' + problems.join('\n  '));
    log('ok');
  } finally {
    try { await cdp.send('Browser.close'); } catch (e) { /* gone */ }
    browser.proc.kill('SIGKILL');
    await new Promise((r) => { if (browser.proc.exitCode !== null) r(); else browser.proc.once('exit', r); });
    try { rmSync(browser.profile, { recursive: true, force: true }); } catch (e) { /* chromium's leftovers */ }
  }
}

main().then(() => process.exit(0), (e) => { console.error('[browser] FAILED:', e.message); process.exit(1); });
