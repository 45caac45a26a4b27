#!/usr/bin/env node
// Lavaland served as an ard.v1 WorldService (protos/ard/v1/world.proto), in JavaScript:
// what the owner of a simulator in another language writes so that the service can design rewards
// for it. Planning is exact (lavaland.js); environments travel by index into the world's sets.
//
//   node lavaland_world.js [--port 50062] [--host 127.0.0.1]
//
// Prints "lavaland (JavaScript) serving on HOST:PORT" once it listens.
"use strict";

const grpc = require("@grpc/grpc-js");
const { loadArdV1 } = require("./proto");
const lavaland = require("./lavaland");

const ROWS_PER_BLOCK = 8192;
const MAX_PAGE = 5000;
const ALL_FEATURES = lavaland.FEATURES.concat(lavaland.EXTRA_FEATURES);
const TASK_FIELDS = [];
for (let r = 0; r < lavaland.SIZE; r++) for (let c = 0; c < lavaland.SIZE; c++) TASK_FIELDS.push(`cell_${r}_${c}`);
TASK_FIELDS.push("start_row", "start_col");
const SET_NAMES = {
  ENVIRONMENT_SET_INITIAL: "initial",
  ENVIRONMENT_SET_CANDIDATE: "candidate",
  ENVIRONMENT_SET_DEPLOY: "deploy",
};

const sets = {};
function environmentSet(name) {
  if (!sets[name]) sets[name] = lavaland.generateSet(name);
  return sets[name];
}

class InvalidArgument extends Error {}

function fail(callback, error) {
  const code = error instanceof InvalidArgument ? grpc.status.INVALID_ARGUMENT : grpc.status.INTERNAL;
  callback({ code, details: error.message });
}

function describeWorld(_call, callback) {
  callback(null, {
    name: "lavaland-js",
    features: lavaland.FEATURES,
    extra_features: lavaland.EXTRA_FEATURES,
    environment_fields: TASK_FIELDS,
    violation_names: lavaland.VIOLATIONS,
    num_initial_environments: lavaland.SETS.initial.count,
    num_candidate_environments: lavaland.SETS.candidate.count,
    num_deploy_environments: lavaland.SETS.deploy.count,
    reward_min: lavaland.rewardMin(),
    true_weights: lavaland.TRUE_WEIGHTS,
    has_difficulty: false,
    can_render: false,
  });
}

function getEnvironments(call, callback) {
  try {
    const name = SET_NAMES[call.request.environment_set];
    if (!name) throw new InvalidArgument(`unknown environment set ${call.request.environment_set}`);
    const maps = environmentSet(name);
    const limit = Math.max(1, Math.min(call.request.limit || MAX_PAGE, MAX_PAGE));
    const page = maps.slice(call.request.offset, call.request.offset + limit);
    callback(null, { offset: call.request.offset, count: page.length, values: page.flat(), difficulty: [] });
  } catch (error) {
    fail(callback, error);
  }
}

function requestedEnvironments(source) {
  if (source.source === "indices") {
    const name = SET_NAMES[source.indices.environment_set];
    if (!name) throw new InvalidArgument("environment indices need a set");
    const maps = environmentSet(name);
    return source.indices.indices.map((i) => {
      if (i >= maps.length) throw new InvalidArgument(`environment index ${i} is outside the set of ${maps.length}`);
      return maps[i];
    });
  }
  if (source.source === "values") {
    const width = TASK_FIELDS.length;
    const values = source.values.values;
    if (values.length % width !== 0) throw new InvalidArgument(`${values.length} values are not rows of ${width}`);
    const maps = [];
    for (let i = 0; i < values.length; i += width) {
      const map = values.slice(i, i + width);
      const problem = lavaland.mapProblem(map);
      if (problem) throw new InvalidArgument(`environment ${maps.length} is not a Lavaland map: ${problem}`);
      maps.push(map);
    }
    return maps;
  }
  throw new InvalidArgument("the request names no environments");
}

function plan(call) {
  try {
    const request = call.request;
    const features = request.features;
    if (!features.length || new Set(features).size !== features.length || features.some((f) => !ALL_FEATURES.includes(f))) {
      throw new InvalidArgument(`features must be distinct names of ${ALL_FEATURES}, got ${features}`);
    }
    const width = features.length;
    if (!request.weights.length || request.weights.length % width !== 0) {
      throw new InvalidArgument(`${request.weights.length} weights are not rows of ${width} features`);
    }
    // world.proto: finite and non-negative; 0 for a feature the session does not use.
    const bad = request.weights.findIndex((w) => !(Number.isFinite(w) && w >= 0));
    if (bad >= 0) {
      throw new InvalidArgument(
        `weights must be finite and non-negative, got ${request.weights[bad]} ` +
          `(row ${Math.floor(bad / width)}, feature ${features[bad % width]})`,
      );
    }
    const weights = [];
    for (let i = 0; i < request.weights.length; i += width) weights.push(request.weights.slice(i, i + width));
    const maps = requestedEnvironments(request.environments || {});
    const rows = [];
    if (request.layout === "PLAN_LAYOUT_PAIRS") {
      if (maps.length !== weights.length) throw new InvalidArgument("pairs need as many environments as weights");
      for (let i = 0; i < maps.length; i++) rows.push([weights[i], maps[i]]);
    } else if (request.layout === "PLAN_LAYOUT_PRODUCT") {
      for (const map of maps) for (const w of weights) rows.push([w, map]); // row c * P + p
    } else {
      throw new InvalidArgument("layout must be PLAN_LAYOUT_PAIRS or PLAN_LAYOUT_PRODUCT");
    }
    const phiByMap = new Map();
    for (let start = 0; start < rows.length; start += ROWS_PER_BLOCK) {
      const stop = Math.min(start + ROWS_PER_BLOCK, rows.length);
      const featureSums = [];
      const violationCounts = [];
      for (let i = start; i < stop; i++) {
        const [w, map] = rows[i];
        if (!phiByMap.has(map)) phiByMap.set(map, lavaland.cellFeatures(map, features));
        const { sums, violations } = lavaland.planOne(w, map, phiByMap.get(map));
        featureSums.push(...sums);
        violationCounts.push(...violations);
      }
      call.write({
        first_row: start,
        num_rows: stop - start,
        features,
        feature_sums: featureSums,
        violation_counts: violationCounts,
      });
    }
    call.end();
  } catch (error) {
    // A server stream ends with a status through its "error" event (destroy() would send none, and
    // the caller would wait for its deadline).
    call.emit("error", {
      code: error instanceof InvalidArgument ? grpc.status.INVALID_ARGUMENT : grpc.status.INTERNAL,
      details: error.message,
    });
  }
}

function renderEnvironment(_call, callback) {
  callback({ code: grpc.status.UNIMPLEMENTED, details: "the JavaScript Lavaland does not draw" });
}

function main(argv) {
  const args = { port: 50062, host: "127.0.0.1" };
  for (let i = 0; i < argv.length; i += 2) {
    if (argv[i] === "--port") args.port = Number(argv[i + 1]);
    else if (argv[i] === "--host") args.host = argv[i + 1];
    else throw new Error(`unknown argument ${argv[i]} (usage: node lavaland_world.js [--port P] [--host H])`);
  }
  const ard = loadArdV1("ard/v1/world.proto");
  const server = new grpc.Server({ "grpc.max_send_message_length": 64 * 1024 * 1024, "grpc.max_receive_message_length": 64 * 1024 * 1024 });
  server.addService(ard.WorldService.service, {
    DescribeWorld: describeWorld,
    GetEnvironments: getEnvironments,
    Plan: plan,
    RenderEnvironment: renderEnvironment,
  });
  server.bindAsync(`${args.host}:${args.port}`, grpc.ServerCredentials.createInsecure(), (error, port) => {
    if (error) {
      console.error(`cannot listen on ${args.host}:${args.port}: ${error.message}`);
      process.exit(1);
    }
    console.log(`lavaland (JavaScript) serving on ${args.host}:${port}`);
  });
  for (const signal of ["SIGINT", "SIGTERM"]) process.on(signal, () => server.tryShutdown(() => process.exit(0)));
}

if (require.main === module) main(process.argv.slice(2));
