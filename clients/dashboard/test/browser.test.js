'use strict';
// End-to-end test in a real browser: two real tetherd (built-in simulator),
// the dashboard server, and Debian's Chromium driven by playwright-core.
//
// Environment:
//   TETHERD               the tetherd binary (required; the test skips without it)
//   TETHER_SOURCE_DIR     tetherd's working directory (default: the repository root)
//   TETHER_ASSETS_DIR     shared assets (else TETHER_DEFAULT_ASSETS_DIR, else ../shared/assets)
//   TETHER_ARTIFACTS_DIR  where dashboard.png goes (default: <repo>/build/artifacts)
//   CHROMIUM              the browser (default /usr/bin/chromium; the test skips without it)
//
// Run: TETHERD=build/server/main/tetherd node --test clients/dashboard/test/browser.test.js

const test = require('node:test');
const assert = require('node:assert/strict');
const fs = require('node:fs');
const path = require('node:path');
const {spawn} = require('node:child_process');
const readline = require('node:readline');

const DASHBOARD_DIR = path.resolve(__dirname, '..');
const REPO = path.resolve(DASHBOARD_DIR, '..', '..');
const SOURCE_DIR = process.env.TETHER_SOURCE_DIR || REPO;
const TETHERD = process.env.TETHERD || '';
const CHROMIUM = process.env.CHROMIUM || '/usr/bin/chromium';
const ASSETS = process.env.TETHER_ASSETS_DIR || process.env.TETHER_DEFAULT_ASSETS_DIR ||
  path.resolve(REPO, '..', 'shared', 'assets');
const PHOTO = path.join(ASSETS, 'images', 'facerec_obama.jpg');
const ARTIFACTS = process.env.TETHER_ARTIFACTS_DIR || path.join(REPO, 'build', 'artifacts');
const SIM_OPERATOR = 'operators/sim-operator';

function skipReason() {
  if (!TETHERD) return 'TETHERD is not set (the tetherd binary to test against)';
  if (!fs.existsSync(TETHERD)) return `TETHERD=${TETHERD} does not exist`;
  if (!fs.existsSync(CHROMIUM)) return `${CHROMIUM} is missing (Debian package chromium)`;
  try {
    require.resolve('playwright-core');
    require.resolve('@grpc/grpc-js');
  } catch {
    return 'node_modules missing: run clients/dashboard/setup';
  }
  return null;
}

const SKIP = skipReason();
if (SKIP) console.log(`dashboard_browser: SKIP: ${SKIP}`);

// ------------------------------------------------------------ processes

const children = new Set();

// Starts a process and resolves with the first stdout line matching re.
function startProcess(cmd, args, opts, re, what) {
  return new Promise((resolve, reject) => {
    const child = spawn(cmd, args, {...opts, stdio: ['ignore', 'pipe', 'pipe']});
    children.add(child);
    const log = [];
    let done = false;
    const timer = setTimeout(() => {
      if (done) return;
      done = true;
      child.kill('SIGKILL');
      reject(new Error(`${what}: not ready after 20 s:\n${log.join('\n')}`));
    }, 20000);
    const onLine = (line) => {
      log.push(line);
      if (log.length > 50) log.shift();
      const m = re.exec(line);
      if (m && !done) {
        done = true;
        clearTimeout(timer);
        resolve({child, match: m, log});
      }
    };
    readline.createInterface({input: child.stdout}).on('line', onLine);
    readline.createInterface({input: child.stderr}).on('line', onLine);
    child.on('exit', (code, signal) => {
      children.delete(child);
      if (!done) {
        done = true;
        clearTimeout(timer);
        reject(new Error(`${what} exited (${code ?? signal}) before it was ready:\n${log.join('\n')}`));
      }
    });
  });
}

async function startTetherd(port) {
  const env = {...process.env};
  if (!env.TETHER_ASSETS_DIR && fs.existsSync(ASSETS)) env.TETHER_ASSETS_DIR = ASSETS;
  const {child, match} = await startProcess(TETHERD, ['--listen', `127.0.0.1:${port || 0}`],
    {cwd: SOURCE_DIR, env}, /serving.*\(port (\d+)/, 'tetherd');
  return {child, port: Number(match[1])};
}

function stopProcess(child) {
  return new Promise((resolve) => {
    if (!child || child.exitCode !== null || child.signalCode !== null) return resolve();
    const t = setTimeout(() => child.kill('SIGKILL'), 5000);
    child.once('exit', () => {
      clearTimeout(t);
      resolve();
    });
    child.kill('SIGTERM');
  });
}

// ------------------------------------------------------------ gRPC, to check what the page did

function trackerClient(port) {
  const grpc = require('@grpc/grpc-js');
  const protoLoader = require('@grpc/proto-loader');
  const def = protoLoader.loadSync('tether/v1/tracker.proto', {
    includeDirs: [path.join(REPO, 'proto')], keepCase: true, longs: String, enums: String, defaults: true,
    oneofs: true,
  });
  const Tracker = grpc.loadPackageDefinition(def).tether.v1.Tracker;
  const client = new Tracker(`127.0.0.1:${port}`, grpc.credentials.createInsecure());
  const call = (method, req) => new Promise((resolve, reject) => {
    client[method](req, {deadline: Date.now() + 5000}, (err, res) => (err ? reject(err) : resolve(res)));
  });
  return {client, call};
}

// ------------------------------------------------------------ the test

test('dashboard in a real browser', {skip: SKIP || false, timeout: 150000}, async (t) => {
  const {chromium} = require('playwright-core');
  const grpcStatus = require('@grpc/grpc-js').status;
  let browser;
  let dashboard;
  let r2;
  let grpc1;
  t.after(async () => {
    if (browser) await browser.close().catch(() => {});
    if (grpc1) grpc1.client.close();
    for (const c of [...children]) await stopProcess(c);
  });

  const started = Date.now();
  const [r1, r2first] = await Promise.all([startTetherd(), startTetherd()]);
  r2 = r2first;
  grpc1 = trackerClient(r1.port);
  const dash = await startProcess(process.execPath,
    [path.join(DASHBOARD_DIR, 'server.js'), '--robot', `r1=127.0.0.1:${r1.port}`,
      '--robot', `r2=127.0.0.1:${r2.port}`, '--port', '0'],
    {cwd: REPO}, /listening on (http:\/\/\S+)/, 'dashboard server');
  dashboard = dash.match[1];
  t.diagnostic(`tetherd r1 :${r1.port}, r2 :${r2.port}; dashboard ${dashboard}`);

  browser = await chromium.launch({
    executablePath: CHROMIUM,
    headless: true,
    args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
      '--disable-component-update', '--disable-sync'],
  });
  const page = await browser.newPage({viewport: {width: 1400, height: 1100}});
  const pageErrors = [];
  page.on('pageerror', (e) => pageErrors.push(e.message));
  page.on('console', (m) => {
    // The 4xx answers the test provokes are logged as "Failed to load resource".
    if (m.type() === 'error' && !/Failed to load resource/.test(m.text())) pageErrors.push(m.text());
  });

  const panel = (robot) => page.locator(`section.robot[data-robot="${robot}"]`);
  const p1 = panel('r1');
  const p2 = panel('r2');

  // Attributes of the elements matching selector, inside the page.
  const sample = (selector, names) => page.$$eval(selector, (els, ns) =>
    els.map((e) => ns.map((n) => e.getAttribute(n)).join(' ')), names);
  // Polls until what() returns a value different from the first one.
  async function expectChange(label, what, timeoutMs = 10000) {
    const first = await what();
    const deadline = Date.now() + timeoutMs;
    for (;;) {
      await page.waitForTimeout(250);
      const now = await what();
      if (JSON.stringify(now) !== JSON.stringify(first)) return [first, now];
      if (Date.now() > deadline) assert.fail(`${label} did not change in ${timeoutMs} ms: ${JSON.stringify(first)}`);
    }
  }

  await t.test('the page loads with one panel per robot, both connected', async () => {
    await page.goto(dashboard);
    assert.equal(await page.title(), 'Tether dashboard');
    await p1.locator('.badge.link[data-state="connected"]').waitFor({timeout: 15000});
    await p2.locator('.badge.link[data-state="connected"]').waitFor({timeout: 15000});
    assert.equal(await page.locator('section.robot').count(), 2);
    await page.locator('#live[data-state="connected"]').waitFor();
    // The top view has its grid, robot and legend.
    assert.ok(await p1.locator('svg.topview .grid line').count() > 10);
    assert.equal(await p1.locator('svg.topview .robot-icon rect').count(), 1);
    const legend = await p1.locator('svg.topview .legend').textContent();
    for (const word of ['UWB 95 %', 'camera 95 %', 'fused 95 %']) assert.ok(legend.includes(word), legend);
  });

  await t.test('UWB, camera and fused ellipses appear and move', async () => {
    for (const kind of ['fused', 'uwb', 'camera']) {
      await p1.locator(`svg.topview ellipse.est[data-kind="${kind}"][data-visible="true"]`)
        .waitFor({state: 'attached', timeout: 20000});
    }
    const attrs = ['cx', 'cy', 'rx', 'ry', 'transform'];
    for (const kind of ['fused', 'uwb', 'camera']) {
      const sel = `section.robot[data-robot="r1"] svg.topview ellipse.est[data-kind="${kind}"]`;
      const [a, b] = await expectChange(`${kind} ellipse`, () => sample(sel, attrs), 15000);
      t.diagnostic(`${kind}: ${a} -> ${b}`);
      const [, , rx, ry] = b[0].split(' ').map(Number);
      assert.ok(rx > 0 && ry > 0 && rx >= ry, `${kind}: rx ${rx} ry ${ry}`);
    }
  });

  await t.test('tracks appear with identity and confidence, and move', async () => {
    await p1.locator(`svg.topview g.track[data-operator="${SIM_OPERATOR}"]`).waitFor({timeout: 10000});
    const label = await p1.locator(`svg.topview g.track[data-operator="${SIM_OPERATOR}"] text`).first().textContent();
    assert.match(label, /^#\d+ sim-operator \d\.\d\d$/);
    const row = p1.locator('.tracks tbody tr', {hasText: SIM_OPERATOR}).first();
    await row.waitFor();
    assert.ok(Number(await row.locator('td.confidence').textContent()) > 0.5);
    await expectChange('track positions', () => sample('section.robot[data-robot="r1"] svg.topview g.track', ['transform']));
    // The followed operator's state and reason, and the latencies.
    await p1.locator('.target .badge.target-state[data-state^="TARGET_STATE_"]').waitFor();
    assert.match(await p1.locator('.target .operator-name').textContent(), /operators\/sim-operator/);
    await p1.locator('.latency tr[data-latency="pose_publish"] td.last', {hasText: /ms$/}).waitFor();
    await p1.locator('.latency tr[data-latency="pose_receipt"] td.last', {hasText: /ms$/}).waitFor();
  });

  await t.test('the status shows the sensors streaming', async () => {
    for (const sensor of ['uwb', 'camera']) {
      const row = p1.locator(`.sensors tr[data-sensor="${sensor}"]`);
      await row.locator('.badge.state[data-state="STATE_STREAMING"]').waitFor({timeout: 10000});
      assert.ok(Number(await row.locator('td.rate').textContent()) > 0, `${sensor} rate`);
      assert.match(await row.locator('td.errors').textContent(), /^\d+$/);
    }
    await p2.locator('.sensors tr[data-sensor="uwb"] .badge.state[data-state="STATE_STREAMING"]').waitFor();
  });

  const opId = `dash-obama-${process.pid}`;
  const opName = `operators/${opId}`;
  const form = p1.locator('form.enroll');

  await t.test('a server error shows in the page (INVALID_ARGUMENT)', async () => {
    await form.locator('input[name="operator_id"]').fill('Not Valid!');
    await form.locator('input[name="display_name"]').fill('Bad id');
    await form.locator('input[name="photos"]').setInputFiles([]);  // CreateOperator alone
    await form.locator('button[type="submit"]').click();
    const err = p1.locator('.errors .error[data-code="INVALID_ARGUMENT"]').first();
    await err.waitFor({timeout: 10000});
    assert.match(await err.textContent(), /operator_id/);
    await err.locator('button').click();
  });

  await t.test('enroll from an uploaded photo, follow, clear, delete', async (st) => {
    if (!fs.existsSync(PHOTO)) {
      console.log(`dashboard_browser: SKIP enrollment: ${PHOTO} missing (set TETHER_ASSETS_DIR)`);
      st.skip(`${PHOTO} missing`);
      return;
    }
    await form.locator('input[name="operator_id"]').fill(opId);
    await form.locator('input[name="display_name"]').fill('Barack Obama');
    await form.locator('input[name="photos"]').setInputFiles(PHOTO);
    await form.locator('button[type="submit"]').click();
    const row = p1.locator(`.operators tr[data-operator="${opName}"]`);
    const failed = p1.locator('.errors .error').first();
    await Promise.race([row.waitFor({timeout: 30000}), failed.waitFor({timeout: 30000})]);
    if (!(await row.count())) {
      const text = await failed.textContent();
      const code = await failed.getAttribute('data-code');
      if (code === 'UNIMPLEMENTED' || code === 'FAILED_PRECONDITION') {
        console.log(`dashboard_browser: SKIP enrollment: tetherd cannot enroll here: ${text}`);
        st.skip(text);
        return;
      }
      assert.fail(`enrollment failed: ${text}`);
    }
    assert.ok(Number(await row.locator('td.face-templates').textContent()) >= 1);
    const op = await grpc1.call('GetOperator', {name: opName});
    assert.equal(op.display_name, 'Barack Obama');
    assert.ok(op.face_templates >= 1, `face_templates ${op.face_templates}`);

    // One more photo for the same operator through the row's "Add photos".
    const [chooser] = await Promise.all([page.waitForEvent('filechooser'), row.locator('button.add-photos').click()]);
    await chooser.setFiles(PHOTO);
    await row.locator('td.face-templates', {hasText: String(op.face_templates + 1)}).waitFor({timeout: 30000});
    assert.equal((await grpc1.call('GetOperator', {name: opName})).face_templates, op.face_templates + 1);

    // Follow the new operator, then clear the target; check both over gRPC.
    await row.locator('button.follow').click();
    await p1.locator('.target .operator-name', {hasText: opName}).waitFor({timeout: 10000});
    assert.equal((await grpc1.call('GetTarget', {})).operator, opName);
    await p1.locator('button.clear-target').click();
    await p1.locator('.target .badge.target-state[data-state="TARGET_STATE_NO_TARGET"]').waitFor({timeout: 10000});
    assert.equal((await grpc1.call('GetTarget', {})).state, 'TARGET_STATE_NO_TARGET');
    await p1.locator('svg.topview ellipse.est[data-kind="fused"][data-visible="false"]').waitFor({state: 'attached'});
    // Back to the simulated operator.
    await p1.locator(`.operators tr[data-operator="${SIM_OPERATOR}"] button.follow`).click();
    await p1.locator('.target .operator-name', {hasText: SIM_OPERATOR}).waitFor({timeout: 10000});
    assert.equal((await grpc1.call('GetTarget', {})).operator, SIM_OPERATOR);

    await row.locator('button.delete').click();
    await row.waitFor({state: 'detached', timeout: 10000});
    await assert.rejects(grpc1.call('GetOperator', {name: opName}), (e) => e.code === grpcStatus.NOT_FOUND);
  });

  await t.test('a robot that goes away shows its error and is reconnected', async () => {
    const port = r2.port;
    await stopProcess(r2.child);
    await p2.locator('.badge.link[data-state="disconnected"]').waitFor({timeout: 10000});
    assert.match(await p2.locator('.link-detail').textContent(), /UNAVAILABLE/);
    // What it showed is cleared, not frozen.
    await p2.locator('svg.topview ellipse.est[data-kind="fused"][data-visible="false"]')
      .waitFor({state: 'attached', timeout: 5000});
    assert.equal(await p2.locator('svg.topview g.track').count(), 0);
    r2 = await startTetherd(port);
    await p2.locator('.badge.link[data-state="connected"]').waitFor({timeout: 20000});
    await p2.locator('svg.topview ellipse.est[data-kind="fused"][data-visible="true"]')
      .waitFor({state: 'attached', timeout: 10000});
  });

  await t.test('screenshot', async () => {
    // Wait for a moment where r1 shows all three ellipses, for a telling picture.
    await p1.locator('svg.topview ellipse.est[data-kind="camera"][data-visible="true"]')
      .waitFor({state: 'attached', timeout: 15000}).catch(() => {});
    fs.mkdirSync(ARTIFACTS, {recursive: true});
    const file = path.join(ARTIFACTS, 'dashboard.png');
    await page.screenshot({path: file, fullPage: true});
    await p1.locator('svg.topview').screenshot({path: path.join(ARTIFACTS, 'dashboard-topview.png')});
    console.log(`dashboard_browser: screenshot ${file}`);
    assert.ok(fs.statSync(file).size > 10000);
  });

  assert.deepEqual(pageErrors, [], 'no errors in the page console');
  t.diagnostic(`took ${((Date.now() - started) / 1000).toFixed(1)} s`);
});
