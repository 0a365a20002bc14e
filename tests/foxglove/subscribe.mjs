// Foxglove's own protocol client (@foxglove/ws-protocol) against a live run:
//   node subscribe.mjs ws://127.0.0.1:PORT SECONDS [--stall]
// subscribes to every channel the server advertises and, after SECONDS or when the server
// closes, prints one JSON object: per topic the messages received, the schema's name and
// encoding, the first and last messages, and the span of log times; every message is parsed
// as JSON.
// --stall: subscribes, then stops reading the socket (a client that has gone quiet).
import protocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = protocol;

const [url, secondsText, mode] = process.argv.slice(2);
const seconds = Number(secondsText ?? "2");
// foxglove-sdk 0.30's server names the protocol foxglove.sdk.v1 and refuses the handshake
// of the name this client asks for, foxglove.websocket.v1, whose messages it speaks: the
// socket offers both names, and the client is shown the one it checks for.
const ws = new WebSocket(url, ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const shown = new Proxy(ws, {
  get(target, key) {
    if (key === "protocol") return FoxgloveClient.SUPPORTED_SUBPROTOCOL;
    const value = Reflect.get(target, key);
    return typeof value === "function" ? value.bind(target) : value;
  },
  set(target, key, value) {
    return Reflect.set(target, key, value);
  },
});
const client = new FoxgloveClient({ ws: shown });
const decoder = new TextDecoder();
const channels = new Map(); // subscription id -> channel
const topics = {};
let badJson = 0;
let done = false;

function finish(why) {
  if (done) return;
  done = true;
  process.stdout.write(JSON.stringify({ why, topics, badJson }) + "\n");
  try {
    client.close();
  } catch {}
  process.exit(0);
}

client.on("advertise", (advertised) => {
  for (const channel of advertised) {
    const id = client.subscribe(channel.id);
    channels.set(id, channel);
    topics[channel.topic] = {
      count: 0,
      schemaName: channel.schemaName,
      schemaEncoding: channel.schemaEncoding,
      encoding: channel.encoding,
      schema: channel.schema,
      first: null,
      last: null,
      firstLogTime: null,
      lastLogTime: null,
    };
  }
  if (mode === "--stall") {
    setTimeout(() => ws._socket.pause(), 50); // subscribed; now it reads nothing more
  }
});

client.on("message", ({ subscriptionId, timestamp, data }) => {
  const channel = channels.get(subscriptionId);
  const entry = topics[channel.topic];
  entry.count += 1;
  const t = Number(timestamp);
  entry.firstLogTime ??= t;
  entry.lastLogTime = t;
  try {
    const body = JSON.parse(decoder.decode(data));
    entry.first ??= body;
    entry.last = body;
  } catch {
    badJson += 1;
  }
});

client.on("error", (error) => finish(`error: ${error?.message ?? error}`));
client.on("close", () => finish("closed by the server"));
setTimeout(() => finish("time"), seconds * 1000);
