#!/usr/bin/env node
// Runs clients/conformance/cases.json through this package's public API.
//
//   node clients/typescript/dist/src/conformance.js --target HOST:PORT [--cases FILE] [--assets DIR]
//
// Prints `PASS <name>`, `FAIL <name>: <reason>` or `SKIP <name>: <reason>` per
// case; exits 1 when any case fails (2 on a usage error).
import * as fs from "node:fs";
import * as path from "node:path";
import {
  errorClassFor,
  IdentifyImageResponse,
  ListTracksResponse,
  Operator,
  SystemStatus,
  Target,
  TargetPose,
  targetStateToJSON,
  TetherClient,
  TetherError,
} from "./index";

interface Step {
  op: string;
  args?: Record<string, unknown>;
  expect?: Record<string, unknown>;
}
interface Case {
  name: string;
  requires_assets?: boolean;
  steps: Step[];
}

class CaseFailure extends Error {}

const PACKAGE_DIR = path.resolve(__dirname, "..", "..");
const SOURCE_DIR = path.resolve(PACKAGE_DIR, "..", "..");

function usage(msg: string): never {
  process.stderr.write(`conformance: ${msg}\n` +
    "usage: conformance --target HOST:PORT [--cases FILE] [--assets DIR] [--deadline-ms MS]\n" +
    "                   [--tls-ca FILE] [--token TOKEN] [--only NAME]...\n");
  process.exit(2);
}

function parseArgs(argv: string[]) {
  const out = {
    target: "",
    cases: process.env.TETHER_CONFORMANCE_CASES || path.join(SOURCE_DIR, "clients", "conformance", "cases.json"),
    assets: process.env.TETHER_ASSETS_DIR || process.env.TETHER_DEFAULT_ASSETS_DIR ||
      path.resolve(SOURCE_DIR, "..", "shared", "assets"),
    deadlineMs: 10_000,
    tlsCa: "",
    token: "",
    only: [] as string[],
  };
  for (let i = 0; i < argv.length; i++) {
    const a = argv[i];
    const [flag, inline] = a.includes("=") ? [a.slice(0, a.indexOf("=")), a.slice(a.indexOf("=") + 1)] : [a, undefined];
    const value = (): string => {
      if (inline !== undefined) return inline;
      if (i + 1 >= argv.length) usage(`${flag} needs a value`);
      return argv[++i];
    };
    switch (flag) {
      case "--target": out.target = value(); break;
      case "--cases": out.cases = value(); break;
      case "--assets": out.assets = value(); break;
      case "--deadline-ms": out.deadlineMs = Number(value()); break;
      case "--tls-ca": out.tlsCa = value(); break;
      case "--token": out.token = value(); break;
      case "--only": out.only.push(value()); break;
      case "-h": case "--help": usage("help");
      // falls through (usage exits)
      default: usage(`unknown argument ${a}`);
    }
  }
  if (!out.target) usage("--target is required");
  return out;
}

/** snake_case -> lowerCamelCase (the generated interfaces' field names). */
function camel(name: string): string {
  return name.replace(/_([a-z0-9])/g, (_, c: string) => c.toUpperCase());
}

/** Replaces ${run} in every string of a JSON value. */
function substitute<T>(value: T, run: string): T {
  if (typeof value === "string") return value.split("${run}").join(run) as unknown as T;
  if (Array.isArray(value)) return value.map((v) => substitute(v, run)) as unknown as T;
  if (value && typeof value === "object") {
    return Object.fromEntries(Object.entries(value).map(([k, v]) => [k, substitute(v, run)])) as T;
  }
  return value;
}

/** A field by proto name: its proto-JSON form (enums by name, timestamps as
 *  strings) where the JSON has it, else the message's own value (defaults). */
function field(message: Record<string, unknown>, json: unknown, protoName: string): unknown {
  const key = camel(protoName);
  const j = json as Record<string, unknown> | null;
  if (j && typeof j === "object" && key in j) return j[key];
  if (key in message) return message[key];
  throw new CaseFailure(`response has no field ${protoName}`);
}

function sameValue(actual: unknown, expected: unknown): boolean {
  if (typeof expected === "number" && typeof actual === "string" && actual.trim() !== "") return Number(actual) === expected;
  return JSON.stringify(actual) === JSON.stringify(expected);
}

function checkFields(message: object, json: unknown, fields: Record<string, unknown>, what: string): void {
  for (const [name, want] of Object.entries(fields)) {
    const got = field(message as Record<string, unknown>, json, name);
    if (!sameValue(got, want)) {
      throw new CaseFailure(`${what}${name} = ${JSON.stringify(got)}, want ${JSON.stringify(want)}`);
    }
  }
}

type Result = { message: object; json: unknown; messages?: object[]; jsons?: unknown[] };

class Runner {
  private readonly client: TetherClient;
  private readonly assets: string;
  private readonly assetsPresent: boolean;

  constructor(client: TetherClient, assets: string) {
    this.client = client;
    this.assets = assets;
    this.assetsPresent = fs.existsSync(assets) && fs.statSync(assets).isDirectory();
  }

  hasAssets(): boolean {
    return this.assetsPresent;
  }

  private asset(rel: unknown): Buffer {
    if (typeof rel !== "string") throw new CaseFailure(`image_asset must be a string, got ${JSON.stringify(rel)}`);
    const p = path.join(this.assets, rel);
    if (!fs.existsSync(p)) throw new CaseFailure(`asset ${p} is missing`);
    return fs.readFileSync(p);
  }

  private image(args: Record<string, unknown>): Buffer {
    if (typeof args.image_base64 === "string") return Buffer.from(args.image_base64, "base64");
    if (args.image_asset !== undefined) return this.asset(args.image_asset);
    throw new CaseFailure("identify_image needs image_base64 or image_asset");
  }

  private images(args: Record<string, unknown>): Buffer[] {
    const out: Buffer[] = [];
    for (const a of (args.image_assets as unknown[] | undefined) ?? []) out.push(this.asset(a));
    for (const b of (args.images_base64 as unknown[] | undefined) ?? []) out.push(Buffer.from(String(b), "base64"));
    if (args.image_asset !== undefined) out.push(this.asset(args.image_asset));
    if (typeof args.image_base64 === "string") out.push(Buffer.from(args.image_base64, "base64"));
    return out;
  }

  async call(op: string, args: Record<string, unknown>): Promise<Result> {
    const c = this.client;
    const opts = typeof args.deadline_s === "number" ? { deadlineMs: args.deadline_s * 1000 } : undefined;
    const str = (k: string): string => {
      const v = args[k];
      if (typeof v !== "string") throw new CaseFailure(`${op} needs a string argument ${k}`);
      return v;
    };
    switch (op) {
      case "system_status": {
        const m = await c.getSystemStatus(opts);
        return { message: m, json: SystemStatus.toJSON(m) };
      }
      case "list_operators": {
        const ops = await c.listAllOperators(Number(args.page_size ?? 0), opts);
        return { message: { operators: ops }, json: { operators: ops.map((o) => Operator.toJSON(o)) } };
      }
      case "create_operator": {
        const m = await c.createOperator(str("operator_id"), str("display_name"), opts);
        return { message: m, json: Operator.toJSON(m) };
      }
      case "get_operator": {
        const m = await c.getOperator(str("name"), opts);
        return { message: m, json: Operator.toJSON(m) };
      }
      case "delete_operator":
        await c.deleteOperator(str("name"), opts);
        return { message: {}, json: {} };
      case "set_target": {
        const m = await c.setTarget(str("operator"), opts);
        return { message: m, json: Target.toJSON(m) };
      }
      case "get_target": {
        const m = await c.getTarget(opts);
        return { message: m, json: Target.toJSON(m) };
      }
      case "clear_target": {
        const m = await c.clearTarget(opts);
        return { message: m, json: Target.toJSON(m) };
      }
      case "list_tracks": {
        const m = await c.listTracks(opts);
        return { message: m, json: ListTracksResponse.toJSON(m) };
      }
      case "identify_image": {
        const m = await c.identifyImage(this.image(args), opts);
        return { message: m, json: IdentifyImageResponse.toJSON(m) };
      }
      case "upload_enrollment_images": {
        const m = await c.uploadEnrollmentImages(str("name"), this.images(args), opts);
        return { message: m, json: Operator.toJSON(m) };
      }
      case "watch_target_pose": {
        const count = Number(args.count ?? 1);
        const watch = c.watchTargetPose({
          maxRateHz: Number(args.max_rate_hz ?? 0),
          includeSources: Boolean(args.include_sources ?? false),
          deadlineMs: opts?.deadlineMs,
          maxAttempts: 3, // a conformance run should fail, not hang, when the server is gone
        });
        const poses = await watch.take(count);
        return { message: poses[0] ?? {}, json: null, messages: poses, jsons: poses.map((p) => TargetPose.toJSON(p)) };
      }
      default:
        throw new CaseFailure(`unknown op ${op}`);
    }
  }

  check(op: string, expect: Record<string, unknown>, result: Result): void {
    for (const [key, want] of Object.entries(expect)) {
      switch (key) {
        case "ok":
          break;
        case "fields":
          checkFields(result.message, result.json, want as Record<string, unknown>, "");
          break;
        case "fields_every": {
          const msgs = result.messages ?? [result.message];
          msgs.forEach((m, i) => checkFields(m, result.jsons?.[i] ?? null, want as Record<string, unknown>, `message ${i}: `));
          break;
        }
        case "contains_operator": {
          const names = ((result.message as { operators?: Operator[] }).operators ?? []).map((o) => o.name);
          if (!names.includes(String(want))) throw new CaseFailure(`${want} not among ${JSON.stringify(names)}`);
          break;
        }
        case "min_tracks": {
          const n = (result.message as ListTracksResponse).tracks?.length ?? 0;
          if (n < Number(want)) throw new CaseFailure(`${n} tracks, want at least ${want}`);
          break;
        }
        case "min_faces": {
          const n = ((result.message as IdentifyImageResponse).people ?? []).filter((p) => p.isFace).length;
          if (n < Number(want)) throw new CaseFailure(`${n} faces, want at least ${want}`);
          break;
        }
        case "min_face_templates": {
          const n = (result.message as Operator).faceTemplates ?? 0;
          if (n < Number(want)) throw new CaseFailure(`${n} face templates, want at least ${want}`);
          break;
        }
        case "min_messages": {
          const n = (result.messages ?? []).length;
          if (n < Number(want)) throw new CaseFailure(`${n} messages, want at least ${want}`);
          break;
        }
        case "increasing": {
          const values = this.numbers(result, String(want));
          for (let i = 1; i < values.length; i++) {
            if (!(values[i] > values[i - 1])) {
              throw new CaseFailure(`${want} not strictly increasing: ${values[i - 1]} then ${values[i]}`);
            }
          }
          break;
        }
        case "min_sequence_step": {
          const values = this.numbers(result, "sequence");
          let best = -Infinity;
          for (let i = 1; i < values.length; i++) best = Math.max(best, values[i] - values[i - 1]);
          if (!(best >= Number(want))) throw new CaseFailure(`largest sequence step ${best}, want at least ${want}`);
          break;
        }
        case "covariance_positive_definite": {
          if (want !== true) break;
          // A pose without a position (searching, lost) has no covariance.
          const messages = result.messages ?? [result.message];
          if (!messages.some((m) => (m as TargetPose).positionM)) {
            throw new CaseFailure(`none of the ${messages.length} messages has a position`);
          }
          messages.forEach((m, i) => {
            const p = m as TargetPose;
            if (!p.positionM) return;
            const c = p.positionCovarianceM2;
            if (!c || !(c.xx > 0 && c.yy > 0 && c.xx * c.yy - c.xy * c.xy > 0)) {
              throw new CaseFailure(`message ${i} (sequence ${p.sequence}, ${targetStateToJSON(p.state)}): ` +
                `position_covariance_m2 ${c ? JSON.stringify(c) : "absent"} is not positive definite`);
            }
          });
          break;
        }
        default:
          throw new CaseFailure(`${op}: unknown expectation ${key}`);
      }
    }
  }

  private numbers(result: Result, protoName: string): number[] {
    return (result.messages ?? []).map((m) => Number(field(m as Record<string, unknown>, null, protoName)));
  }

  async runStep(step: Step, index: number): Promise<void> {
    const expect = step.expect ?? { ok: true };
    const where = `step ${index + 1} (${step.op})`;
    let result: Result;
    try {
      result = await this.call(step.op, step.args ?? {});
    } catch (e) {
      if (e instanceof CaseFailure) throw new CaseFailure(`${where}: ${e.message}`);
      if (!(e instanceof TetherError)) throw new CaseFailure(`${where}: not a TetherError: ${String(e)}`);
      if (expect.error === undefined) throw new CaseFailure(`${where}: ${e.codeName}: ${e.details}`);
      if (e.codeName !== expect.error) {
        throw new CaseFailure(`${where}: got ${e.codeName} (${e.details}), want ${expect.error}`);
      }
      const cls = errorClassFor(e.code);
      if (!(e instanceof cls) || cls === TetherError) {
        throw new CaseFailure(`${where}: ${e.codeName} surfaced as ${e.constructor.name}, not a dedicated subclass`);
      }
      const prefix = expect.message_starts_with;
      if (typeof prefix === "string" && !e.details.startsWith(prefix)) {
        throw new CaseFailure(`${where}: message ${JSON.stringify(e.details)} does not start with ${JSON.stringify(prefix)}`);
      }
      return;
    }
    if (expect.error !== undefined) throw new CaseFailure(`${where}: succeeded, want ${expect.error}`);
    const rest = { ...expect };
    delete rest.message_starts_with;
    try {
      this.check(step.op, rest, result);
    } catch (e) {
      if (e instanceof CaseFailure) throw new CaseFailure(`${where}: ${e.message}`);
      throw e;
    }
  }
}

async function main(): Promise<number> {
  const args = parseArgs(process.argv.slice(2));
  let doc: { cases?: Case[] };
  try {
    doc = JSON.parse(fs.readFileSync(args.cases, "utf8"));
  } catch (e) {
    usage(`cannot read ${args.cases}: ${(e as Error).message}`);
  }
  const cases = (doc.cases ?? []).filter((c) => args.only.length === 0 || args.only.includes(c.name));
  const run = Date.now().toString(36) + Math.floor(Math.random() * 36 ** 4).toString(36);
  const client = new TetherClient(args.target, {
    deadlineMs: args.deadlineMs,
    tls: args.tlsCa ? { caFile: args.tlsCa } : undefined,
    token: args.token || undefined,
  });
  const runner = new Runner(client, args.assets);
  let failed = 0;
  try {
    for (const c of cases) {
      if (c.requires_assets && !runner.hasAssets()) {
        console.log(`SKIP ${c.name}: assets not found at ${args.assets} (set TETHER_ASSETS_DIR or --assets)`);
        continue;
      }
      try {
        const steps = substitute(c.steps, run);
        for (let i = 0; i < steps.length; i++) await runner.runStep(steps[i], i);
        console.log(`PASS ${c.name}`);
      } catch (e) {
        failed++;
        const reason = e instanceof Error ? e.message : String(e);
        console.log(`FAIL ${c.name}: ${reason.replace(/\s*\n\s*/g, " ")}`);
      }
    }
  } finally {
    client.close();
  }
  return failed > 0 ? 1 : 0;
}

main().then(
  (code) => process.exit(code),
  (e) => {
    process.stderr.write(`conformance: ${e instanceof Error ? e.stack : String(e)}\n`);
    process.exit(2);
  },
);
