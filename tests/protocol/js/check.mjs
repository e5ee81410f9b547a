// Reads a reformation MCAP file with @mcap/core (the TypeScript reference reader) and prints
// a JSON summary, so the Python tests can compare it with what was written.
// Usage: node check.mjs FILE [--stream]   (--stream: McapStreamReader, for truncated files)
import { readFile } from "node:fs/promises";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { decompress } from "fzstd";

const decompressHandlers = {
  zstd: (data, size) => decompress(data, new Uint8Array(Number(size))),
};

function summary() {
  return { messages: 0, topics: {}, schemas: {}, encodings: {}, metadata: {}, attachments: {},
           badJson: 0, lastStamp: null, done: false };
}

function noteMessage(out, channel, schema, msg) {
  out.messages += 1;
  out.topics[channel.topic] = (out.topics[channel.topic] ?? 0) + 1;
  const encodings = (out.encodings[channel.topic] ??= []);
  if (!encodings.includes(channel.messageEncoding)) encodings.push(channel.messageEncoding);
  if (schema) {
    out.schemas[schema.name] = schema.encoding;
    JSON.parse(new TextDecoder().decode(schema.data));  // the schema itself must be JSON
  }
  if (channel.messageEncoding === "json") {
    try {
      const obj = JSON.parse(new TextDecoder().decode(msg.data));
      if (typeof obj.stamp_ns === "number" && Number(msg.publishTime) > 0) out.lastStamp = Number(msg.publishTime);
    } catch {
      out.badJson += 1;
    }
  }
}

async function indexed(bytes) {
  const readable = {
    size: async () => BigInt(bytes.byteLength),
    read: async (offset, length) => bytes.subarray(Number(offset), Number(offset + length)),
  };
  const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
  const out = summary();
  for await (const msg of reader.readMessages({ validateCrcs: true })) {
    const channel = reader.channelsById.get(msg.channelId);
    noteMessage(out, channel, reader.schemasById.get(channel.schemaId), msg);
  }
  for await (const m of reader.readMetadata()) out.metadata[m.name] = Object.fromEntries(m.metadata);
  for await (const a of reader.readAttachments()) out.attachments[a.name] = { mediaType: a.mediaType, size: a.data.byteLength };
  out.statisticsMessages = reader.statistics ? Number(reader.statistics.messageCount) : null;
  out.done = true;
  return out;
}

function streamed(bytes) {
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  reader.append(bytes);
  const out = summary();
  const channels = new Map();
  const schemas = new Map();
  for (let rec; (rec = reader.nextRecord()); ) {
    if (rec.type === "Schema") schemas.set(rec.id, rec);
    else if (rec.type === "Channel") channels.set(rec.id, rec);
    else if (rec.type === "Message") {
      const channel = channels.get(rec.channelId);
      noteMessage(out, channel, schemas.get(channel.schemaId), rec);
    } else if (rec.type === "Metadata") out.metadata[rec.name] = Object.fromEntries(rec.metadata);
    else if (rec.type === "Attachment") out.attachments[rec.name] = { mediaType: rec.mediaType, size: rec.data.byteLength };
  }
  out.done = reader.done();
  out.bytesRemaining = reader.bytesRemaining();
  return out;
}

const [path, mode] = process.argv.slice(2);
const bytes = new Uint8Array(await readFile(path));
const out = mode === "--stream" ? streamed(bytes) : await indexed(bytes);
process.stdout.write(JSON.stringify(out) + "\n");
