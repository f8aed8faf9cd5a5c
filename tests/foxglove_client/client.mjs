// A Foxglove WebSocket client built only of the Foxglove app's own libraries: the official
// ws-protocol client (foxglove.websocket.v1), the ROS 1 message parser and deserializer.
// node client.mjs URL N TOPIC...: subscribes to each TOPIC as the server advertises it,
// prints one JSON line per decoded message ({"topic", "schemaName", "message"}), and
// exits 0 once every TOPIC has given N messages (exit 1 after 120 s, or on an error).
import wsProtocol from "@foxglove/ws-protocol";
import rosmsg from "@foxglove/rosmsg";
import serialization from "@foxglove/rosmsg-serialization";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol, { parse } = rosmsg, { MessageReader } = serialization;

const [url, n, ...topics] = process.argv.slice(2);
const want = Number(n);
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const bySubscription = new Map();
const counts = Object.fromEntries(topics.map((t) => [t, 0]));
const bigints = (_, v) => (typeof v === "bigint" ? Number(v) : v);

setTimeout(() => { console.error(`timed out: ${JSON.stringify(counts)}`); process.exit(1); }, 120000);
client.on("error", (e) => { console.error(`error: ${e}`); process.exit(1); });
client.on("open", () => console.error(`open: ${ws.protocol}`));
client.on("advertise", (channels) => {
  for (const c of channels) {
    if (!topics.includes(c.topic)) continue;
    const decode = c.encoding === "json"
      ? (data) => JSON.parse(new TextDecoder().decode(data))
      : ((reader) => (data) => reader.readMessage(data))(new MessageReader(parse(c.schema)));
    bySubscription.set(client.subscribe(c.id), { topic: c.topic, schemaName: c.schemaName, decode });
  }
});
client.on("message", ({ subscriptionId, data }) => {
  const sub = bySubscription.get(subscriptionId);
  if (!sub || counts[sub.topic] >= want) return;
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  console.log(JSON.stringify({ topic: sub.topic, schemaName: sub.schemaName, message: sub.decode(bytes) }, bigints));
  counts[sub.topic] += 1;
  if (topics.every((t) => counts[t] >= want)) {
    ws.on("close", () => process.exit(0));     // after the closing handshake
    client.close();
  }
});
