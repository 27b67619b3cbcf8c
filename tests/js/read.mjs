// Independent MCAP reader for armctl logs (npm @mcap/core + @mcap/nodejs + @mcap/support).
//
//   node tests/js/read.mjs LOG.mcap            # indexed reader (needs a finished file)
//   node tests/js/read.mjs --stream LOG.mcap   # stream reader (also reads truncated files)
//
// Prints one JSON object: topics (schema, encodings, message count, first/last log time as
// decimal strings, sequence problems, decode failures: JSON, or ROS 2 CDR decoded from the
// channel's ros2msg schema by Foxglove's own decoder, whose first message is printed as
// `first`), schemas (parsed JSON schemas; ros2msg ones as text), attachments (name, media
// type, size), metadata, statistics. CRCs are validated where present.
import { open, readFile } from "node:fs/promises";
import { parse as parseMsg } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import { loadDecompressHandlers } from "@mcap/support";

const args = process.argv.slice(2);
const stream = args.includes("--stream");
const path = args.filter((a) => !a.startsWith("--"))[0];
if (!path) {
  process.stderr.write("usage: node read.mjs [--stream] LOG.mcap\n");
  process.exit(2);
}

const textDecoder = new TextDecoder();
const decompressHandlers = await loadDecompressHandlers();

function cdrReader(channel, schema) {
  if (channel.messageEncoding !== "cdr" || !schema || schema.encoding !== "ros2msg") return null;
  try {
    return new MessageReader(parseMsg(textDecoder.decode(schema.data), { ros2: true }));
  } catch {
    return undefined; // a schema Foxglove's parser refuses: every message a decode error
  }
}

function plain(v) {
  if (typeof v === "bigint") return v.toString();
  if (ArrayBuffer.isView(v)) return Array.from(v, plain);
  if (Array.isArray(v)) return v.map(plain);
  if (v !== null && typeof v === "object") {
    return Object.fromEntries(Object.entries(v).map(([k, x]) => [k, plain(x)]));
  }
  if (typeof v === "number" && !Number.isFinite(v)) return String(v); // NaN, inf in JSON
  return v;
}

function newTopic(channel, schema) {
  return {
    _cdr: cdrReader(channel, schema),
    schema: schema ? schema.name : "",
    schema_encoding: schema ? schema.encoding : "",
    message_encoding: channel.messageEncoding,
    metadata: Object.fromEntries(channel.metadata),
    count: 0,
    first_ns: null,
    last_ns: null,
    sequence_errors: 0,
    decode_errors: 0,
    _lastSeq: null,
  };
}

function countMessage(t, msg) {
  t.count += 1;
  const time = msg.logTime;
  if (t.first_ns === null || time < BigInt(t.first_ns)) t.first_ns = time.toString();
  if (t.last_ns === null || time > BigInt(t.last_ns)) t.last_ns = time.toString();
  if (t._lastSeq !== null && msg.sequence !== t._lastSeq + 1) t.sequence_errors += 1;
  t._lastSeq = msg.sequence;
  try {
    if (t._cdr === undefined) throw new Error("no decoder");
    const obj = t._cdr ? t._cdr.readMessage(msg.data) : JSON.parse(textDecoder.decode(msg.data));
    if (obj === null || typeof obj !== "object") t.decode_errors += 1;
    else if (t._cdr && t.first === undefined) t.first = plain(obj);
  } catch {
    t.decode_errors += 1;
  }
}

function schemaJson(schema) {
  if (schema.encoding === "ros2msg") return textDecoder.decode(schema.data);
  if (schema.encoding !== "jsonschema") return null;
  return JSON.parse(textDecoder.decode(schema.data));
}

function finish(out, topics) {
  for (const t of Object.values(topics)) {
    delete t._lastSeq;
    delete t._cdr;
  }
  out.topics = topics;
  out.message_count = Object.values(topics).reduce((a, t) => a + t.count, 0);
  process.stdout.write(JSON.stringify(out) + "\n");
}

async function readIndexed() {
  const handle = await open(path, "r");
  try {
    const reader = await McapIndexedReader.Initialize({
      readable: new FileHandleReadable(handle),
      decompressHandlers,
    });
    const topics = {};
    const schemas = {};
    for (const s of reader.schemasById.values()) schemas[s.name] = schemaJson(s);
    const byId = new Map();
    for (const ch of reader.channelsById.values()) {
      const t = newTopic(ch, reader.schemasById.get(ch.schemaId));
      topics[ch.topic] = t;
      byId.set(ch.id, t);
    }
    for await (const msg of reader.readMessages({ validateCrcs: true })) {
      countMessage(byId.get(msg.channelId), msg);
    }
    const attachments = [];
    for await (const a of reader.readAttachments({ validateCrcs: true })) {
      attachments.push({
        name: a.name,
        media_type: a.mediaType,
        size: a.data.byteLength,
        log_time_ns: a.logTime.toString(),
      });
    }
    const metadata = {};
    for await (const m of reader.readMetadata()) metadata[m.name] = Object.fromEntries(m.metadata);
    const st = reader.statistics;
    finish(
      {
        reader: "indexed",
        truncated: false,
        error: null,
        profile: reader.header.profile,
        library: reader.header.library,
        schemas,
        attachments,
        metadata,
        statistics: st
          ? {
              message_count: Number(st.messageCount),
              channel_count: st.channelCount,
              attachment_count: st.attachmentCount,
              metadata_count: st.metadataCount,
              chunk_count: st.chunkCount,
              message_start_ns: st.messageStartTime.toString(),
              message_end_ns: st.messageEndTime.toString(),
            }
          : null,
      },
      topics,
    );
  } finally {
    await handle.close();
  }
}

async function readStream() {
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  reader.append(new Uint8Array(await readFile(path)));
  const topics = {};
  const schemas = {};
  const schemasById = new Map();
  const byId = new Map();
  const attachments = [];
  const metadata = {};
  let profile = null;
  let library = null;
  let error = null;
  let footer = false;
  for (;;) {
    let rec;
    try {
      rec = reader.nextRecord();
    } catch (e) {
      error = String(e && e.message ? e.message : e);
      break;
    }
    if (rec === undefined) break;
    switch (rec.type) {
      case "Header":
        profile = rec.profile;
        library = rec.library;
        break;
      case "Schema":
        schemasById.set(rec.id, rec);
        schemas[rec.name] = schemaJson(rec);
        break;
      case "Channel":
        if (!byId.has(rec.id)) {
          const t = newTopic(rec, schemasById.get(rec.schemaId));
          topics[rec.topic] = t;
          byId.set(rec.id, t);
        }
        break;
      case "Message":
        countMessage(byId.get(rec.channelId), rec);
        break;
      case "Attachment":
        attachments.push({
          name: rec.name,
          media_type: rec.mediaType,
          size: rec.data.byteLength,
          log_time_ns: rec.logTime.toString(),
        });
        break;
      case "Metadata":
        metadata[rec.name] = Object.fromEntries(rec.metadata);
        break;
      case "Footer":
        footer = true;
        break;
      default:
        break;
    }
  }
  const truncated = error !== null || !reader.done() || !footer;
  if (truncated && error === null) error = `stream ended early (${reader.bytesRemaining()} bytes left)`;
  finish(
    { reader: "stream", truncated, error, profile, library, schemas, attachments, metadata, statistics: null },
    topics,
  );
}

try {
  if (stream) await readStream();
  else await readIndexed();
} catch (e) {
  process.stderr.write(`read.mjs: ${e && e.stack ? e.stack : e}\n`);
  process.exit(1);
}
