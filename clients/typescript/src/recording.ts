// Reads a tetherd recording (--record FILE): LogRecord messages, each preceded
// by its size as a base-128 varint (see docs/api.md#recordings).
import * as fs from "node:fs";
import { LogRecord } from "../generated/tether/v1/recording";

/** Parses a whole recording held in memory. */
export function* parseRecording(data: Uint8Array): Generator<LogRecord> {
  let pos = 0;
  while (pos < data.length) {
    let size = 0;
    let shift = 0;
    for (;;) {
      if (pos >= data.length) throw new Error(`recording: truncated size at byte ${pos}`);
      const b = data[pos++];
      size += (b & 0x7f) * 2 ** shift;
      if ((b & 0x80) === 0) break;
      shift += 7;
      if (shift > 49) throw new Error(`recording: bad size at byte ${pos}`);
    }
    if (pos + size > data.length) throw new Error(`recording: truncated record at byte ${pos}`);
    yield LogRecord.decode(data.subarray(pos, pos + size));
    pos += size;
  }
}

/** Reads the recording at `path`. */
export function readRecording(path: string): Generator<LogRecord> {
  return parseRecording(fs.readFileSync(path));
}
