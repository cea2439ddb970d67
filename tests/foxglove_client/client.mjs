// A Foxglove WebSocket protocol client for pkm's tests, as the Foxglove app connects: FoxgloveClient
// of @foxglove/ws-protocol over the `ws` package, each channel's ros2msg schema parsed with
// @foxglove/rosmsg and its CDR messages decoded with @foxglove/rosmsg2-serialization.
//
//   node client.mjs --url ws://127.0.0.1:8765 [--topics /joint_states,/pkm/margins/measured]
//        [--count 5] [--timeout 20] [--call '/pkm_controller/enable={"data":true}'] [--parameters]
//        [--set '/pkm_controller.command_timeout_s=2.0'] [--stream [--decode-all]]
//
// Subscribes to every advertised channel (or those of --topics), waits until each of --topics has
// `count` messages (or the timeout), optionally calls services (request JSON encoded to CDR with
// the advertised request schema) and reads the parameters, then prints one JSON object on stdout:
// {subprotocol, serverInfo, channels, received, window, samples, services, calls, parameters, errors}
// (window: per topic the first and last message's log time, ns).
// --stream (the benchmark's client): subscribe to every channel and keep receiving until SIGINT or
// SIGTERM (or the timeout), then print; --decode-all decodes every message, as the app's panels do.

// The @foxglove packages are CommonJS: their exports come through the default import.
import wsProtocol from "@foxglove/ws-protocol";
import rosmsg from "@foxglove/rosmsg";
import serialization from "@foxglove/rosmsg2-serialization";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;
const { parse } = rosmsg;
const { MessageReader, MessageWriter } = serialization;

// foxglove-sdk 0.30 accepts "foxglove.sdk.v1"; the ws-protocol client's own is "foxglove.websocket.v1".
const SUBPROTOCOLS = ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL];

function parseArgs(argv) {
  const args = { url: "ws://127.0.0.1:8765", topics: [], count: 3, timeout: 20, calls: [], parameters: false,
    stream: false, decodeAll: false, set: null };
  for (let i = 0; i < argv.length; i++) {
    const flag = argv[i];
    const value = () => argv[++i];
    if (flag === "--url") args.url = value();
    else if (flag === "--topics") args.topics = value().split(",").filter(Boolean);
    else if (flag === "--count") args.count = Number(value());
    else if (flag === "--timeout") args.timeout = Number(value());
    else if (flag === "--call") {
      const text = value();
      const at = text.indexOf("=");
      args.calls.push({ name: at < 0 ? text : text.slice(0, at), request: at < 0 ? {} : JSON.parse(text.slice(at + 1)) });
    } else if (flag === "--parameters") args.parameters = true;
    else if (flag === "--stream") args.stream = true;
    else if (flag === "--set") {
      const text = value();
      const at = text.indexOf("=");
      args.set = { name: text.slice(0, at), value: JSON.parse(text.slice(at + 1)) };
    }
    else if (flag === "--decode-all") args.decodeAll = true;
    else throw new Error(`unknown argument ${flag}`);
  }
  return args;
}

// JSON of decoded messages: bigint (64-bit integers) as numbers, typed arrays as plain arrays.
function plain(value) {
  if (typeof value === "bigint") return Number(value);
  if (ArrayBuffer.isView(value)) return Array.from(value, plain);
  if (Array.isArray(value)) return value.map(plain);
  if (value && typeof value === "object") {
    return Object.fromEntries(Object.entries(value).map(([k, v]) => [k, plain(v)]));
  }
  return value;
}

function definitions(schemaText) {
  return parse(schemaText, { ros2: true });
}

const args = parseArgs(process.argv.slice(2));
const out = {
  subprotocol: null, serverInfo: null, channels: [], received: {}, window: {}, samples: {}, statuses: [],
  setResult: null, services: [], calls: {},
  parameters: null, errors: [],
};
function note(text) { if (out.errors.length < 50) out.errors.push(text); } // bounded: a stream may fail often
const readers = new Map(); // subscription id -> {topic, reader}
const ws = new WebSocket(args.url, SUBPROTOCOLS);
const client = new FoxgloveClient({ ws });
let finished = false;

function finish(code) {
  if (finished) return;
  finished = true;
  try { client.close(); } catch { /* already closed */ }
  // Exit once the report is written: to a pipe, stdout is asynchronous, and process.exit() right
  // after write() cut a report longer than the pipe's 64 KB (the bench's long runs).
  process.stdout.write(JSON.stringify(out) + "\n", () => process.exit(code));
}

const timer = setTimeout(() => { note(`timeout after ${args.timeout} s`); finish(0); }, args.timeout * 1000);

client.on("open", () => { out.subprotocol = ws.protocol; });
client.on("error", (error) => { note(String(error?.message ?? error)); });
client.on("close", () => { if (!finished) { note("connection closed"); finish(1); } });
client.on("serverInfo", (info) => { out.serverInfo = info; });
client.on("status", (status) => { out.statuses.push({ level: status.level, message: status.message }); });

client.on("advertise", (channels) => {
  for (const channel of channels) {
    out.channels.push({ id: channel.id, topic: channel.topic, encoding: channel.encoding,
      schemaName: channel.schemaName, schemaEncoding: channel.schemaEncoding });
    if (args.topics.length && !args.topics.includes(channel.topic)) continue;
    try {
      const reader = new MessageReader(definitions(channel.schema));
      readers.set(client.subscribe(channel.id), { topic: channel.topic, reader });
    } catch (error) {
      note(`${channel.topic}: schema not parsed: ${error.message}`);
    }
  }
});

client.on("message", ({ subscriptionId, timestamp, data }) => {
  const entry = readers.get(subscriptionId);
  if (!entry) return;
  out.received[entry.topic] = (out.received[entry.topic] ?? 0) + 1;
  const window = (out.window[entry.topic] ??= [Number(timestamp), 0]); // log times (ns), first and last
  window[1] = Number(timestamp);
  const samples = (out.samples[entry.topic] ??= []);
  if (args.decodeAll && samples.length >= args.count) {
    try { entry.reader.readMessage(data); } catch (error) { note(`${entry.topic}: not decoded: ${error.message}`); }
  } else if (samples.length < args.count) {
    try {
      samples.push(plain(entry.reader.readMessage(data)));
    } catch (error) {
      note(`${entry.topic}: not decoded: ${error.message}`);
    }
  }
  maybeDone();
});

const services = new Map(); // name -> advertised service
const pendingCalls = new Map(); // call id -> {name, reader}
let callsStarted = false;
client.on("advertiseServices", (advertised) => {
  for (const service of advertised) {
    services.set(service.name, service);
    out.services.push({ name: service.name, type: service.type,
      requestEncoding: service.request?.encoding, requestSchemaName: service.request?.schemaName });
  }
});

client.on("serviceCallResponse", (response) => {
  const pending = pendingCalls.get(response.callId);
  if (!pending) return;
  pendingCalls.delete(response.callId);
  try {
    out.calls[pending.name] = { response: plain(pending.reader.readMessage(response.data)), encoding: response.encoding };
  } catch (error) {
    out.calls[pending.name] = { error: `response not decoded: ${error.message}` };
  }
  maybeDone();
});
client.on("serviceCallFailure", (failure) => {
  const pending = pendingCalls.get(failure.callId);
  if (!pending) return;
  pendingCalls.delete(failure.callId);
  out.calls[pending.name] = { error: failure.message };
  maybeDone();
});

client.on("parameterValues", (message) => {
  if (message.id === "pkm-set") out.setResult = plain(message.parameters);
  else out.parameters = plain(message.parameters);
  maybeDone();
});

let nextCallId = 1;
function startCalls() {
  if (callsStarted) return;
  callsStarted = true;
  for (const call of args.calls) {
    const service = services.get(call.name);
    if (!service) { out.calls[call.name] = { error: "not advertised" }; continue; }
    const request = service.request;
    const response = service.response;
    const callId = nextCallId++;
    const writer = new MessageWriter(definitions(request.schema));
    pendingCalls.set(callId, { name: call.name, reader: new MessageReader(definitions(response.schema)) });
    client.sendServiceCallRequest({ serviceId: service.id, callId, encoding: request.encoding,
      data: writer.writeMessage(call.request) });
  }
}

let parametersAsked = false;
let setSent = false;
function maybeDone() {
  if (args.stream) return; // until a signal or the timeout
  const topicsDone = args.topics.every((t) => (out.samples[t]?.length ?? 0) >= args.count);
  if (!topicsDone) return;
  startCalls();
  if (args.parameters && !parametersAsked) {
    parametersAsked = true;
    // The server reads the parameters back from the nodes about once a second: ask until they come.
    const ask = () => {
      if (out.parameters && out.parameters.length) return;
      client.getParameters([], "pkm-test");
      setTimeout(ask, 500);
    };
    ask();
  }
  const callsDone = pendingCalls.size === 0 && Object.keys(out.calls).length === args.calls.length;
  const parametersDone = !args.parameters || (out.parameters && out.parameters.length > 0);
  if (parametersDone && args.set && !setSent) {
    setSent = true;
    client.setParameters([args.set], "pkm-set");
  }
  const setDone = !args.set || out.setResult !== null;
  if (callsDone && parametersDone && setDone) {
    clearTimeout(timer);
    finish(0);
  }
}
for (const signal of ["SIGINT", "SIGTERM"]) {
  process.on(signal, () => { clearTimeout(timer); finish(0); });
}
// With no topics to wait for, calls and parameters start once the services are advertised.
setTimeout(maybeDone, 500);
setInterval(maybeDone, 250);
