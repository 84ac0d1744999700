#!/usr/bin/env node
// Generates typed messages and grpc-js service clients from proto/tether/v1/*.proto
// into generated/ (gitignored) with ts-proto, run by protoc (Debian's
// /usr/bin/protoc, or $PROTOC).
//
//   node scripts/generate.js [--proto-dir DIR] [--out DIR]
"use strict";
const { execFileSync } = require("node:child_process");
const fs = require("node:fs");
const path = require("node:path");

const pkg = path.resolve(__dirname, "..");
const args = process.argv.slice(2);
function arg(name, dflt) {
  const i = args.indexOf(name);
  return i >= 0 && i + 1 < args.length ? args[i + 1] : dflt;
}
const protoDir = path.resolve(arg("--proto-dir", process.env.TETHER_PROTO_DIR || path.join(pkg, "..", "..", "proto")));
const outDir = path.resolve(arg("--out", path.join(pkg, "generated")));

function findProtoc() {
  if (process.env.PROTOC) return process.env.PROTOC;
  if (fs.existsSync("/usr/bin/protoc")) return "/usr/bin/protoc";
  return "protoc";
}
const protoc = findProtoc();

// The well-known types (google/protobuf/timestamp.proto, empty.proto) ship with
// protoc's include directory (Debian: libprotobuf-dev puts them in /usr/include).
const includes = [protoDir];
for (const dir of [process.env.PROTOC_INCLUDE, "/usr/include", "/usr/local/include"]) {
  if (dir && fs.existsSync(path.join(dir, "google", "protobuf", "timestamp.proto"))) {
    includes.push(dir);
    break;
  }
}

const plugin = path.join(pkg, "node_modules", ".bin",
  process.platform === "win32" ? "protoc-gen-ts_proto.cmd" : "protoc-gen-ts_proto");
if (!fs.existsSync(plugin)) {
  console.error(`generate: ${plugin} is missing: run clients/typescript/setup (npm ci) first`);
  process.exit(1);
}

const protos = ["tether/v1/types.proto", "tether/v1/tracker.proto", "tether/v1/recording.proto"];
const options = [
  "outputServices=grpc-js",   // TrackerClient / TrackerService for @grpc/grpc-js
  "env=node",
  "esModuleInterop=true",
  "forceLong=number",         // uint64 counters as numbers (throws beyond 2^53)
  "useDate=true",             // google.protobuf.Timestamp as Date (millisecond precision)
  "useExactTypes=false",
  "exportCommonSymbols=false",
  "outputPartialMethods=true",
].join(",");

fs.rmSync(outDir, { recursive: true, force: true });
fs.mkdirSync(outDir, { recursive: true });
const argv = [
  `--plugin=protoc-gen-ts_proto=${plugin}`,
  `--ts_proto_out=${outDir}`,
  `--ts_proto_opt=${options}`,
  ...includes.map((d) => `-I${d}`),
  ...protos.map((p) => path.join(protoDir, p)),
];
try {
  execFileSync(protoc, argv, { stdio: "inherit" });
} catch (e) {
  console.error(`generate: ${protoc} failed (${e.message})`);
  process.exit(1);
}
console.log(`generate: ${protos.length} protos -> ${path.relative(process.cwd(), outDir) || "."}`);
