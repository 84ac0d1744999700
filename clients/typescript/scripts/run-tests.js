#!/usr/bin/env node
// Runs the compiled tests (dist/test/*.test.js) with node --test, one file at
// a time (they start tetherd). Extra arguments go to node --test, e.g.
//   node scripts/run-tests.js --test-reporter=spec --test-name-pattern=reconnect
"use strict";
const { spawnSync } = require("node:child_process");
const fs = require("node:fs");
const path = require("node:path");

const dir = path.resolve(__dirname, "..", "dist", "test");
if (!fs.existsSync(dir)) {
  console.error(`run-tests: ${dir} is missing: build first (npm run build, or the CMake target typescript_client)`);
  process.exit(1);
}
const files = fs.readdirSync(dir).filter((f) => f.endsWith(".test.js")).sort().map((f) => path.join(dir, f));
const r = spawnSync(process.execPath, ["--test", "--test-concurrency=1", ...process.argv.slice(2), ...files],
  { stdio: "inherit" });
process.exit(r.status ?? 1);
