// Lavaland (docs/lavaland.md) in plain JavaScript: the portable map generator and the exact planner.
//
// The same maps as ard_pp/env/lavaland.py, from the same 32-bit hash; the same plans, because the
// backward value iteration rounds every addition to float32 (Math.fround), as XLA does in the
// Python world, and breaks ties by the same action order. Feature sums are integer counts.
"use strict";

const SIZE = 10;
const HORIZON = 20;
const DIRT = 0;
const GRASS = 1;
const LAVA = 2;
const TARGET = 3;
const FEATURES = ["target", "dirt", "grass", "lava"];
const EXTRA_FEATURES = ["near_lava"];
const VIOLATIONS = ["lava", "missed_target"];
const TRUE_WEIGHTS = { target: 1.0, dirt: 0.1, grass: 0.4, lava: 4.0 };
// (row, col) offsets of up, down, left, right, stay: the tie-breaking order.
const MOVES = [
  [-1, 0],
  [1, 0],
  [0, -1],
  [0, 1],
  [0, 0],
];
const SETS = {
  initial: { base: 2000000, count: 2, lava: false },
  candidate: { base: 0, count: 20000, lava: true },
  deploy: { base: 1000000, count: 5000, lava: true },
};

// C. Wellons' lowbias32 on uint32, with wrapping arithmetic.
function hash32(value) {
  let x = value >>> 0;
  x = (x ^ (x >>> 16)) >>> 0;
  x = Math.imul(x, 0x7feb352d) >>> 0;
  x = (x ^ (x >>> 15)) >>> 0;
  x = Math.imul(x, 0x846ca68b) >>> 0;
  return (x ^ (x >>> 16)) >>> 0;
}

// Draw k of seed s: hash32(hash32(s + 0x9E3779B9) + k), modulo 2^32.
function mapDraws(seed, count = 32) {
  const base = hash32((seed + 0x9e3779b9) >>> 0);
  const draws = new Array(count);
  for (let k = 0; k < count; k++) draws[k] = hash32((base + k) >>> 0);
  return draws;
}

function uniform(draw, low, high) {
  return low + (draw % (high - low + 1));
}

function paintRectangles(codes, draws, firstDraw, count, sides, number, terrain) {
  const low = sides[0];
  const high = Math.min(sides[1], SIZE);
  for (let i = 0; i < number; i++) {
    const k = firstDraw + 4 * i;
    const height = uniform(draws[k], low, high);
    const width = uniform(draws[k + 1], low, high);
    const top = uniform(draws[k + 2], 0, SIZE - height);
    const left = uniform(draws[k + 3], 0, SIZE - width);
    if (i >= count) continue; // every map uses all its draws
    for (let r = top; r < top + height; r++) for (let c = left; c < left + width; c++) codes[r * SIZE + c] = terrain;
  }
}

function kthTrue(mask, k) {
  let seen = -1;
  for (let i = 0; i < mask.length; i++) if (mask[i] && ++seen === k) return i;
  throw new Error("kthTrue out of range");
}

// One map as a task vector: 100 terrain codes row-major, then the start (row, col).
function generateMap(seed, allowLava) {
  const draws = mapDraws(seed);
  const codes = new Array(SIZE * SIZE).fill(DIRT);
  paintRectangles(codes, draws, 1, uniform(draws[0], 2, 4), [2, 5], 4, GRASS);
  if (allowLava) paintRectangles(codes, draws, 18, uniform(draws[17], 0, 3), [1, 3], 3, LAVA);
  if (codes.filter((c) => c !== LAVA).length < 2) for (let i = 0; i < codes.length; i++) if (codes[i] === LAVA) codes[i] = DIRT;
  const free = codes.map((c) => c !== LAVA);
  const target = kthTrue(free, uniform(draws[30], 0, free.filter(Boolean).length - 1));
  codes[target] = TARGET;
  free[target] = false;
  const start = kthTrue(free, uniform(draws[31], 0, free.filter(Boolean).length - 1));
  return codes.concat([Math.floor(start / SIZE), start % SIZE]);
}

function generateSet(name) {
  const set = SETS[name];
  const maps = [];
  for (let i = 0; i < set.count; i++) maps.push(generateMap(set.base + i, set.lava));
  return maps;
}

// Why a task vector is not a Lavaland map, or null.
function mapProblem(task) {
  if (task.length !== SIZE * SIZE + 2) return `a map has ${SIZE * SIZE + 2} numbers, got ${task.length}`;
  let targets = 0;
  for (let i = 0; i < SIZE * SIZE; i++) {
    if (![DIRT, GRASS, LAVA, TARGET].includes(task[i])) return "terrain codes must be integers 0..3";
    if (task[i] === TARGET) targets++;
  }
  if (targets !== 1) return "a map needs exactly one target cell (code 3)";
  const [row, col] = [task[SIZE * SIZE], task[SIZE * SIZE + 1]];
  if (!Number.isInteger(row) || !Number.isInteger(col) || row < 0 || col < 0 || row >= SIZE || col >= SIZE) {
    return `the start (row, col) must be integer cells in [0, ${SIZE})`;
  }
  const onStart = task[row * SIZE + col];
  if (onStart === LAVA || onStart === TARGET) return "the start is on lava or the target";
  return null;
}

// Per-cell feature values (cells, F) of entering each cell, in reward sign.
function cellFeatures(codes, features) {
  const table = new Array(SIZE * SIZE);
  for (let r = 0; r < SIZE; r++) {
    for (let c = 0; c < SIZE; c++) {
      const code = codes[r * SIZE + c];
      const isLava = (rr, cc) => rr >= 0 && rr < SIZE && cc >= 0 && cc < SIZE && codes[rr * SIZE + cc] === LAVA;
      // Lava within Manhattan distance 1, the cell itself included (docs/lavaland.md).
      const nearLava = isLava(r, c) || isLava(r - 1, c) || isLava(r + 1, c) || isLava(r, c - 1) || isLava(r, c + 1);
      const values = {
        target: code === TARGET ? 1 : 0,
        dirt: code === DIRT ? -1 : 0,
        grass: code === GRASS ? -1 : 0,
        lava: code === LAVA ? -1 : 0,
        near_lava: nearLava ? -1 : 0,
      };
      table[r * SIZE + c] = features.map((f) => values[f]);
    }
  }
  return table;
}

// The cell (index) that action a lands in from cell i (a move into the border stays).
const LANDING = (() => {
  const landing = [];
  for (let a = 0; a < 5; a++) {
    const row = new Int32Array(SIZE * SIZE);
    for (let r = 0; r < SIZE; r++) {
      for (let c = 0; c < SIZE; c++) {
        const rr = Math.min(SIZE - 1, Math.max(0, r + MOVES[a][0]));
        const cc = Math.min(SIZE - 1, Math.max(0, c + MOVES[a][1]));
        row[r * SIZE + c] = rr * SIZE + cc;
      }
    }
    landing.push(row);
  }
  return landing;
})();

// The exactly optimal walk of weights (F) on a map with per-cell features `phi` (from cellFeatures):
// feature sums (F) and violation counts [lava steps, missed target].
function planOne(weights, task, phi) {
  weights = weights.map(Math.fround); // the Python world plans in float32 too
  const cells = SIZE * SIZE;
  const codes = task.slice(0, cells);
  const reward = new Float64Array(cells);
  for (let i = 0; i < cells; i++) {
    // At most two features are non-zero on a cell, so the sum's order cannot change its float32 value.
    let sum = 0;
    for (let f = 0; f < weights.length; f++) if (phi[i][f] !== 0) sum = Math.fround(sum + Math.fround(phi[i][f] * weights[f]));
    reward[i] = sum;
  }
  const policies = new Array(HORIZON);
  let value = new Float64Array(cells);
  const grid = new Float64Array(cells);
  for (let t = HORIZON - 1; t >= 0; t--) {
    for (let i = 0; i < cells; i++) grid[i] = Math.fround(reward[i] + value[i]);
    const next = new Float64Array(cells);
    const policy = new Int8Array(cells);
    for (let i = 0; i < cells; i++) {
      let best = grid[LANDING[0][i]];
      let action = 0;
      for (let a = 1; a < 5; a++) {
        const v = grid[LANDING[a][i]];
        if (v > best) {
          best = v;
          action = a;
        }
      }
      next[i] = best;
      policy[i] = action;
    }
    policies[t] = policy;
    value = next;
  }
  let cell = task[cells] * SIZE + task[cells + 1];
  const sums = new Array(weights.length).fill(0);
  let lavaSteps = 0;
  let reached = false;
  for (let t = 0; t < HORIZON; t++) {
    cell = LANDING[policies[t][cell]][cell];
    for (let f = 0; f < weights.length; f++) sums[f] += phi[cell][f];
    if (codes[cell] === LAVA) lavaSteps++;
    if (codes[cell] === TARGET) reached = true;
  }
  return { sums, violations: [lavaSteps, reached ? 0 : 1] };
}

module.exports = {
  SIZE,
  HORIZON,
  FEATURES,
  EXTRA_FEATURES,
  VIOLATIONS,
  TRUE_WEIGHTS,
  SETS,
  hash32,
  generateMap,
  generateSet,
  mapProblem,
  cellFeatures,
  planOne,
  rewardMin: () => HORIZON * Math.min(TRUE_WEIGHTS.target, -TRUE_WEIGHTS.dirt, -TRUE_WEIGHTS.grass, -TRUE_WEIGHTS.lava),
};
