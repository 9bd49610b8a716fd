// Reads a run file with the official TypeScript MCAP reader (the one Foxglove uses)
// and prints what it found as JSON: tests/test_archive_js.py compares it with Python.
const { McapIndexedReader } = require("@mcap/core");
const { FileHandleReadable } = require("@mcap/nodejs");
const { loadDecompressHandlers } = require("@mcap/support");
const fs = require("fs/promises");
(async () => {
  const fh = await fs.open(process.argv[2], "r");
  const reader = await McapIndexedReader.Initialize({
    readable: new FileHandleReadable(fh), decompressHandlers: await loadDecompressHandlers() });
  const out = { channels: [], schemas: [], messages: 0,
                metadata: [], attachments: [] };
  for (const ch of reader.channelsById.values()) out.channels.push({ topic: ch.topic, enc: ch.messageEncoding, schemaId: ch.schemaId });
  for (const s of reader.schemasById.values()) out.schemas.push({ name: s.name, encoding: s.encoding, schema: JSON.parse(new TextDecoder().decode(s.data)) });
  out.rows = [];
  for await (const m of reader.readMessages()) {
    const obj = JSON.parse(new TextDecoder().decode(m.data));
    out.rows.push({ log_time: m.logTime.toString(), sequence: m.sequence, data: obj });
    out.messages++;
  }
  for await (const md of reader.readMetadata()) out.metadata.push({ name: md.name, data: Object.fromEntries(md.metadata) });
  for await (const a of reader.readAttachments()) out.attachments.push({ name: a.name, mediaType: a.mediaType, data: Buffer.from(a.data).toString("base64") });
  console.log(JSON.stringify(out));
  await fh.close();
})().catch((e) => { console.error(e); process.exit(1); });
