// Reads an exported MCAP file with @mcap/core (the TypeScript reference reader) and prints, per
// channel, its topic, encodings, schema (name, encoding, data as base64) and message count, and
// the first and last message of each channel (base64), so a Python test can decode them itself.
// Usage: node foxglove_check.mjs MODULES_DIR FILE   (MODULES_DIR: where @mcap/core is installed)
import { readFile } from "node:fs/promises";
import { createRequire } from "node:module";
import { join } from "node:path";

const [modules, path] = process.argv.slice(2);
const require = createRequire(join(modules, "package.json"));
const { McapIndexedReader } = require("@mcap/core");
const { decompress } = require("fzstd");

const bytes = new Uint8Array(await readFile(path));
const readable = {
  size: async () => BigInt(bytes.byteLength),
  read: async (offset, length) => bytes.subarray(Number(offset), Number(offset + length)),
};
const reader = await McapIndexedReader.Initialize({
  readable, decompressHandlers: { zstd: (data, size) => decompress(data, new Uint8Array(Number(size))) },
});
const b64 = (u8) => Buffer.from(u8).toString("base64");
const channels = {};
for await (const msg of reader.readMessages({ validateCrcs: true })) {
  const ch = reader.channelsById.get(msg.channelId);
  const schema = reader.schemasById.get(ch.schemaId);
  const out = (channels[ch.id] ??= {
    topic: ch.topic, messageEncoding: ch.messageEncoding, count: 0,
    schemaName: schema?.name ?? "", schemaEncoding: schema?.encoding ?? "",
    schema: schema ? b64(schema.data) : "", first: null, last: null,
  });
  out.count += 1;
  out.first ??= b64(msg.data);
  out.last = b64(msg.data);
}
process.stdout.write(JSON.stringify({ profile: reader.header.profile, library: reader.header.library,
                                      channels: Object.values(channels) }) + "\n");
