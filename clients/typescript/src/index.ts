// @tether/client: TypeScript client for tether.v1 (tetherd).
export {
  TetherClient,
  operatorName,
  makeCredentials,
  OPERATOR_PREFIX,
  type TetherClientOptions,
  type TlsOptions,
  type CallOptions,
  type ListOperatorsOptions,
  type StreamTargetPoseOptions,
  type WatchOptions,
} from "./client";
export { Stream, Watch, type ReconnectOptions, type ReconnectEvent } from "./stream";
export * from "./errors";
// The generated messages (typed interfaces plus encode/decode/fromPartial/toJSON).
export * from "../generated/tether/v1/tracker";
export * from "../generated/tether/v1/types";
export * as recording from "../generated/tether/v1/recording";
export { readRecording, parseRecording } from "./recording";
