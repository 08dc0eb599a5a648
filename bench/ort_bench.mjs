// ONNX Runtime (onnxruntime-node, CPU) timing of one exported backbone, run by bench/compare.py in its own
// process so that the peak RSS it reports is ORT's alone. Prints one JSON line on stdout.
//
//   node bench/ort_bench.mjs --ort-prefix DIR --model M.onnx --input X.f32 --shape 1,3,128,512
//                            [--threads 1] [--warmup 1] [--runs 3] [--logits-out L.f32]
//
// DIR is the `npm install --prefix` folder holding node_modules/onnxruntime-node. X.f32 is the input as raw
// little-endian float32 (row-major, the given shape). --logits-out writes the first output of the first run
// as raw float32, for the logits check against omniloc. Session: intraOpNumThreads = T, interOpNumThreads = 1,
// graphOptimizationLevel 'all', sequential execution (the CPU execution provider's defaults otherwise).
import { createRequire } from 'node:module';
import { readFileSync, writeFileSync } from 'node:fs';
import path from 'node:path';

function parseArgs(argv) {
  const known = new Set(['ort-prefix', 'model', 'input', 'shape', 'threads', 'warmup', 'runs', 'logits-out']);
  const a = { threads: '1', warmup: '1', runs: '3' };
  for (let i = 0; i < argv.length; i += 2) {
    const key = argv[i].replace(/^--/, '');
    if (!argv[i].startsWith('--') || !known.has(key) || i + 1 >= argv.length)
      throw new Error(`ort_bench: bad argument '${argv[i]}' (expected --key value, keys: ${[...known].join(', ')})`);
    a[key] = argv[i + 1];
  }
  for (const k of ['ort-prefix', 'model', 'input', 'shape'])
    if (a[k] === undefined) throw new Error(`ort_bench: --${k} is required`);
  const int = (k, min) => {
    const v = Number(a[k]);
    if (!Number.isInteger(v) || v < min) throw new Error(`ort_bench: --${k} '${a[k]}' must be an integer >= ${min}`);
    return v;
  };
  const shape = a.shape.split(',').map(Number);
  if (shape.some((d) => !Number.isInteger(d) || d <= 0)) throw new Error(`ort_bench: bad --shape '${a.shape}'`);
  return { ...a, shape, threads: int('threads', 1), warmup: int('warmup', 0), runs: int('runs', 1) };
}

function median(sorted) {
  const n = sorted.length;
  return n % 2 ? sorted[(n - 1) / 2] : 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]);
}

async function main() {
  const a = parseArgs(process.argv.slice(2));
  // The package lives in a private prefix, not next to this script: resolve it from there.
  const require = createRequire(path.join(path.resolve(a['ort-prefix']), 'package.json'));
  const ort = require('onnxruntime-node');

  const count = a.shape.reduce((p, d) => p * d, 1);
  const bytes = readFileSync(a.input);
  if (bytes.length !== count * 4)
    throw new Error(`ort_bench: ${a.input} has ${bytes.length} bytes, shape [${a.shape}] needs ${count * 4}`);
  // Copy into a fresh, aligned buffer (a Buffer may be a slice of a shared pool at any offset).
  const data = new Float32Array(count);
  new Uint8Array(data.buffer).set(bytes);

  const t0 = performance.now();
  const session = await ort.InferenceSession.create(a.model, {
    executionProviders: ['cpu'],
    intraOpNumThreads: a.threads,
    interOpNumThreads: 1,
    graphOptimizationLevel: 'all',
    executionMode: 'sequential',
  });
  const loadMs = performance.now() - t0;
  const feeds = { [session.inputNames[0]]: new ort.Tensor('float32', data, a.shape) };
  const outName = session.outputNames[0];

  let first = null;
  for (let i = 0; i < a.warmup; ++i) {
    const out = await session.run(feeds);
    if (first === null) first = out[outName];
  }
  const times = [];
  for (let i = 0; i < a.runs; ++i) {
    const s = performance.now();
    const out = await session.run(feeds);
    times.push(performance.now() - s);
    if (first === null) first = out[outName];
  }
  if (a['logits-out']) {
    const f = first.data;
    writeFileSync(a['logits-out'], Buffer.from(f.buffer, f.byteOffset, f.byteLength));
  }
  const sorted = [...times].sort((x, y) => x - y);
  const result = {
    peer: 'ort',
    ort_version: ort.env.versions?.node ?? 'unknown',
    threads: a.threads,
    warmup: a.warmup,
    runs: a.runs,
    load_ms: loadMs,
    min_ms: sorted[0],
    median_ms: median(sorted),
    max_ms: sorted[sorted.length - 1],
    times_ms: times,
    output_shape: first.dims,
    // resourceUsage().maxRSS is in kilobytes (getrusage's ru_maxrss): the VmHWM of this process.
    peak_rss_mb: process.resourceUsage().maxRSS / 1024,
  };
  await session.release();
  process.stdout.write(JSON.stringify(result) + '\n');
}

main().catch((e) => {
  // Our own errors (bad arguments, input size) read best as one line; anything else keeps its stack.
  const own = e instanceof Error && e.message.startsWith('ort_bench:');
  process.stderr.write(`${own ? e.message : e && e.stack ? e.stack : e}\n`);
  process.exit(1);
});
