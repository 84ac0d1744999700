// Test helpers: start the real tetherd (env TETHERD) on a free port, find the assets.
import { ChildProcess, spawn } from "node:child_process";
import * as fs from "node:fs";
import * as net from "node:net";
import * as path from "node:path";

/** The repository root (clients/typescript/dist/test -> ../../../..). */
export const SOURCE_DIR = process.env.TETHER_SOURCE_DIR || path.resolve(__dirname, "..", "..", "..", "..");

/** Why tests that need tetherd are skipped, or false when it is available. */
export function tetherdSkipReason(): string | false {
  const bin = process.env.TETHERD;
  if (!bin) return "TETHERD is not set (the tetherd binary to test against; ctest sets it)";
  try {
    fs.accessSync(bin, fs.constants.X_OK);
  } catch {
    return `TETHERD=${bin} is not an executable file`;
  }
  return false;
}

/** The shared assets (photos): TETHER_ASSETS_DIR, else TETHER_DEFAULT_ASSETS_DIR,
 *  else ../shared/assets from the source tree. */
export function assetsDir(): string {
  return process.env.TETHER_ASSETS_DIR || process.env.TETHER_DEFAULT_ASSETS_DIR ||
    path.resolve(SOURCE_DIR, "..", "shared", "assets");
}

/** Why tests that need the photos are skipped, or false. */
export function assetsSkipReason(): string | false {
  const dir = path.join(assetsDir(), "images");
  return fs.existsSync(dir) ? false : `assets not found at ${dir} (set TETHER_ASSETS_DIR)`;
}

export function asset(rel: string): Buffer {
  return fs.readFileSync(path.join(assetsDir(), rel));
}

/** A port that was free a moment ago. */
export function freePort(): Promise<number> {
  return new Promise((resolve, reject) => {
    const srv = net.createServer();
    srv.on("error", reject);
    srv.listen(0, "127.0.0.1", () => {
      const port = (srv.address() as net.AddressInfo).port;
      srv.close(() => resolve(port));
    });
  });
}

export interface Tetherd {
  port: number;
  target: string;
  proc: ChildProcess;
  output(): string;
  /** Sends `signal` and waits for the process to exit. */
  stop(signal?: NodeJS.Signals): Promise<void>;
}

/** Starts tetherd on 127.0.0.1:port (built-in simulator) and waits for "serving". */
export async function startTetherd(port?: number, extraArgs: string[] = [], timeoutMs = 30_000): Promise<Tetherd> {
  const bin = process.env.TETHERD as string;
  const p = port ?? (await freePort());
  // The port may still be held for a moment after a previous tetherd exited: retry the bind.
  for (let attempt = 0; ; attempt++) {
    try {
      return await startOnce(bin, p, extraArgs, timeoutMs);
    } catch (e) {
      if (attempt >= 10 || !/exited|address/i.test((e as Error).message)) throw e;
      await sleep(300);
    }
  }
}

function startOnce(bin: string, port: number, extraArgs: string[], timeoutMs: number): Promise<Tetherd> {
  return new Promise((resolve, reject) => {
    const proc = spawn(bin, ["--listen", `127.0.0.1:${port}`, ...extraArgs], {
      cwd: SOURCE_DIR,
      stdio: ["ignore", "pipe", "pipe"],
    });
    let out = "";
    let ready = false;
    const exited = new Promise<void>((r) => proc.once("exit", () => r()));
    const onData = (chunk: Buffer) => {
      out += chunk.toString();
      if (out.length > 200_000) out = out.slice(-100_000);
      if (!ready && /serving/.test(out)) {
        ready = true;
        clearTimeout(timer);
        resolve({
          port,
          target: `127.0.0.1:${port}`,
          proc,
          output: () => out,
          stop: async (signal: NodeJS.Signals = "SIGTERM") => {
            if (proc.exitCode === null && proc.signalCode === null) proc.kill(signal);
            await exited;
          },
        });
      }
    };
    proc.stdout?.on("data", onData);
    proc.stderr?.on("data", onData);
    proc.once("error", (e) => {
      clearTimeout(timer);
      reject(e);
    });
    proc.once("exit", (code, sig) => {
      if (!ready) {
        clearTimeout(timer);
        reject(new Error(`tetherd exited (${code ?? sig}) before serving:\n${out}`));
      }
    });
    const timer = setTimeout(() => {
      proc.kill("SIGKILL");
      reject(new Error(`tetherd did not print "serving" within ${timeoutMs} ms:\n${out}`));
    }, timeoutMs);
  });
}

export function sleep(ms: number): Promise<void> {
  return new Promise((r) => setTimeout(r, ms));
}

/** A token unique to this run, for operator ids. */
export function runToken(): string {
  return Date.now().toString(36) + Math.floor(Math.random() * 36 ** 3).toString(36);
}
