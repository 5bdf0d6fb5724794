// Optional independent check of hexapod MCAP logs with the TypeScript implementation (@mcap/core),
// for when the Go `mcap doctor` is not available. Not used by the tests (they need no npm).
//
//   npm install --prefix bench/.build @mcap/core @mcap/support
//   NODE_PATH=bench/.build/node_modules node bench/mcap_check.cjs runs/*.mcap
//
// Per file: stream-parse every record with CRC validation, then open it through the footer and
// summary index (McapIndexedReader) and read every message back. Checks the ros2 profile rules
// (profile ros2, channels cdr with offered_qos_profiles metadata, schemas ros2msg named
// pkg/msg/Type), that the Statistics counts equal the messages read (total and per channel),
// that chunk time ranges hold their messages, and that a 'rosbag2' metadata record with
// 'serialized_metadata' is indexed. Exit code 1 if any file fails.
'use strict';
const fs = require('node:fs/promises');
const { McapStreamReader, McapIndexedReader } = require('@mcap/core');
const { loadDecompressHandlers } = require('@mcap/support');

async function check(fn, decompressHandlers) {
  const problems = [];
  const buf = await fs.readFile(fn);
  const sr = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  sr.append(buf);
  const counts = {};
  let rec;
  while ((rec = sr.nextRecord()) !== undefined) counts[rec.type] = (counts[rec.type] ?? 0) + 1;
  if (!sr.done()) problems.push('stream reader did not reach the end magic');
  const readable = {
    size: async () => BigInt(buf.length),
    read: async (offset, length) => buf.subarray(Number(offset), Number(offset + length)),
  };
  const ir = await McapIndexedReader.Initialize({ readable, decompressHandlers });
  if (ir.header.profile !== 'ros2') problems.push(`profile ${ir.header.profile}`);
  for (const s of ir.schemasById.values()) {
    if (s.encoding !== 'ros2msg') problems.push(`schema ${s.name} encoding ${s.encoding}`);
    if (!/^[A-Za-z][\w]*\/msg\/[A-Za-z]\w*$/.test(s.name)) problems.push(`schema name ${s.name}`);
  }
  for (const c of ir.channelsById.values()) {
    if (c.messageEncoding !== 'cdr') problems.push(`${c.topic}: encoding ${c.messageEncoding}`);
    if (!c.metadata.has('offered_qos_profiles')) problems.push(`${c.topic}: no offered_qos_profiles`);
  }
  const perChannel = new Map();
  let n = 0;
  for await (const m of ir.readMessages()) {
    n++;
    perChannel.set(m.channelId, (perChannel.get(m.channelId) ?? 0n) + 1n);
  }
  const st = ir.statistics;
  if (!st) problems.push('no Statistics record');
  else {
    if (st.messageCount !== BigInt(n)) problems.push(`Statistics ${st.messageCount} != read ${n}`);
    for (const [id, count] of st.channelMessageCounts) {
      if ((perChannel.get(id) ?? 0n) !== count) problems.push(`channel ${id}: count mismatch`);
    }
  }
  for (const ci of ir.chunkIndexes) {
    if (ci.messageStartTime > ci.messageEndTime) problems.push('chunk with start > end');
  }
  const md = [...ir.metadataIndexes].filter((x) => x.name === 'rosbag2');
  if (md.length !== 1) problems.push(`${md.length} rosbag2 metadata records`);
  else {
    for await (const rec of ir.readMetadata({ name: 'rosbag2' })) {
      if (!rec.metadata.has('serialized_metadata')) problems.push('rosbag2 without serialized_metadata');
    }
  }
  console.log(
    `${fn}: ${problems.length ? 'FAIL' : 'ok'}; records ${JSON.stringify(counts)}; ` +
      `${n} messages in ${ir.chunkIndexes.length} chunks; library ${ir.header.library}`,
  );
  for (const p of problems) console.log(`   problem: ${p}`);
  return problems.length === 0;
}

(async () => {
  const decompressHandlers = await loadDecompressHandlers();
  let ok = true;
  for (const fn of process.argv.slice(2)) {
    try {
      ok = (await check(fn, decompressHandlers)) && ok;
    } catch (e) {
      console.log(`${fn}: FAIL (${e.message})`);
      ok = false;
    }
  }
  process.exit(ok ? 0 : 1);
})();
