#!/usr/bin/env node
// Drives a whole assisted-design loop against a running ard.v1 server, the way a tool written in
// another language would: create a session, hand over proxies, ask for proposals, answer them,
// evaluate, plan a risk-averse deployment, export the reward card, render, delete. Loads the
// .proto at run time (no generated JavaScript).
//
//   node design_loop.js 127.0.0.1:50051 [--token T] [--iterations 2] [--world highway|lavaland]
//                       [--planner PRESET]   (one of the world's planner presets; default: its default)
//
// Exits 0 and prints "design loop ok" when every call behaved; non-zero with the error otherwise.
"use strict";

const crypto = require("crypto");
const grpc = require("@grpc/grpc-js");
const { loadArdV1 } = require("./proto");
const protobuf = require("protobufjs");

// What this designer knows of each world: the reward it has in mind, and (for the highway) the
// environments it starts from. Lavaland sessions start from the world's own initial maps, which
// the server registers as env-0 and env-1 when a session names none.
const WORLDS = {
  highway: {
    trueWeights: { dist_cars: 1.0, dist_lanes: 1.25, dist_fences: 2.675, dist_objects: 1.125, speed: 2.5, control: 2.0 },
    initial: [
      [-0.5, -0.5, -0.08, -0.5, 0.12, -0.9],
      [-0.8, -0.5, -0.12, 0.5, 0.12, -0.6],
    ],
  },
  lavaland: { trueWeights: { target: 1.0, dirt: 0.1, grass: 0.4, lava: 4.0 }, initial: null },
};

function parseArgs(argv) {
  const args = { address: argv[0], token: "", iterations: 2, world: "highway", planner: "" };
  for (let i = 1; i < argv.length; i += 2) {
    if (argv[i] === "--token") args.token = argv[i + 1];
    else if (argv[i] === "--iterations") args.iterations = Number(argv[i + 1]);
    else if (argv[i] === "--world") args.world = argv[i + 1];
    else if (argv[i] === "--planner") args.planner = argv[i + 1];
    else throw new Error(`unknown argument ${argv[i]}`);
  }
  if (!args.address) {
    throw new Error("usage: node design_loop.js HOST:PORT [--token T] [--iterations N] [--world W] [--planner P]");
  }
  if (!WORLDS[args.world]) throw new Error(`this client knows the worlds ${Object.keys(WORLDS)}, not ${args.world}`);
  return args;
}

function loadClient(address) {
  const ard = loadArdV1("ard/v1/ard.proto");
  return new ard.RewardDesignService(address, grpc.credentials.createInsecure());
}

function call(client, metadata, method, request) {
  return new Promise((resolve, reject) => {
    const deadline = new Date(Date.now() + 300000);
    client[method](request, metadata, { deadline }, (error, response) => (error ? reject(error) : resolve(response)));
  });
}

// google.rpc.Status and BadRequest, to read the field violations of an INVALID_ARGUMENT (they
// travel in the grpc-status-details-bin trailer; the googleapis protos are small enough to inline).
const RPC_TYPES = protobuf.Root.fromJSON({
  nested: {
    google: {
      nested: {
        protobuf: { nested: { Any: { fields: { type_url: { type: "string", id: 1 }, value: { type: "bytes", id: 2 } } } } },
        rpc: {
          nested: {
            Status: {
              fields: {
                code: { type: "int32", id: 1 },
                message: { type: "string", id: 2 },
                details: { rule: "repeated", type: "google.protobuf.Any", id: 3 },
              },
            },
            BadRequest: {
              fields: { field_violations: { rule: "repeated", type: "FieldViolation", id: 1 } },
              nested: {
                FieldViolation: { fields: { field: { type: "string", id: 1 }, description: { type: "string", id: 2 } } },
              },
            },
          },
        },
      },
    },
  },
});

// The [field, description] pairs of an INVALID_ARGUMENT error ([] when it carries none).
function fieldViolations(error) {
  const details = error.metadata ? error.metadata.get("grpc-status-details-bin") : [];
  if (!details.length) return [];
  const status = RPC_TYPES.lookupType("google.rpc.Status").decode(details[0]);
  const badRequest = RPC_TYPES.lookupType("google.rpc.BadRequest");
  return status.details
    .filter((any) => any.type_url.endsWith("google.rpc.BadRequest"))
    .flatMap((any) => badRequest.decode(any.value).field_violations.map((v) => [v.field, v.description]));
}

function propose(client, metadata, request) {
  return new Promise((resolve, reject) => {
    let result = null;
    let progressEvents = 0;
    const stream = client.ProposeEnvironment(request, metadata);
    stream.on("data", (event) => {
      if (event.event === "progress") progressEvents += 1;
      if (event.event === "result") result = event.result;
    });
    stream.on("error", reject);
    stream.on("end", () => (result ? resolve({ result, progressEvents }) : reject(new Error("no result"))));
  });
}

// A proxy: the designer's reward scaled per feature (scale: feature -> factor, default 1).
function proxyFor(trueWeights, scale = {}) {
  return Object.fromEntries(Object.entries(trueWeights).map(([f, w]) => [f, w * (scale[f] ?? 1)]));
}

function check(condition, message) {
  if (!condition) throw new Error(`check failed: ${message}`);
}

async function main() {
  const args = parseArgs(process.argv.slice(2));
  const client = loadClient(args.address);
  const metadata = new grpc.Metadata();
  if (args.token) metadata.set("authorization", `Bearer ${args.token}`);

  const world = WORLDS[args.world];
  const trueWeights = world.trueWeights;
  // A mistake first, as a tool in development makes them: the service says which field is wrong.
  try {
    await call(client, metadata, "CreateSession", { config: { world: args.world, beta: -1 } });
    throw new Error("check failed: a negative beta was accepted");
  } catch (error) {
    check(error.code === grpc.status.INVALID_ARGUMENT, `expected INVALID_ARGUMENT, got ${error.code}`);
    const violations = fieldViolations(error);
    check(violations.some(([field]) => field === "config.beta"), `field violations ${JSON.stringify(violations)}`);
    console.log(`field violation shown: ${violations.map(([f, d]) => `${f}: ${d}`).join("; ")}`);
  }
  const created = await call(client, metadata, "CreateSession", {
    config: {
      world: args.world,
      mode: "INFERENCE_MODE_JOINT",
      num_normalisers: 60,
      num_particles: 400,
      rejuvenation_steps: 2,
      num_candidates: 4,
      num_proposal_particles: 8,
      seed: 7,
      initial_environments: (world.initial || []).map((task) => ({ task })),
      planner: args.planner, // "": the world's default planner, echoed back by its preset name
    },
  });
  const planner = created.session.config.planner;
  check(planner && (!args.planner || planner === args.planner), `the session plans with ${planner}`);
  const id = created.session.session_id;
  const features = created.session.features;
  check(features.every((f) => f in trueWeights), `session features ${features} are this designer's`);
  console.log(`created session ${id} with environments ${created.session.environments.map((e) => e.environment_id)}`);

  // The designer's first two proxies, on the initial environments (by id).
  let version = 0;
  // The second proxy nearly forgets the feature the true reward weighs most.
  const heaviest = Object.entries(trueWeights).sort((a, b) => b[1] - a[1])[0][0];
  const scaleAll = Object.fromEntries(features.map((f) => [f, 1.1]));
  const proxies = [proxyFor(trueWeights, scaleAll), proxyFor(trueWeights, { [heaviest]: 0.2 })];
  for (const [i, envId] of ["env-0", "env-1"].entries()) {
    const answer = await call(client, metadata, "UpdateBelief", {
      session_id: id,
      proxy: proxies[i],
      environments: [{ environment_id: envId }],
      request_id: `node-${id}-${i}`,
      expected_version: version,
    });
    check(answer.version === version + 1, `version ${answer.version} after update ${i}`);
    version = answer.version;
    const means = answer.summary.features.map((f) => `${f.feature}=${f.mean.toFixed(2)}`).join(" ");
    console.log(`update ${i + 1}: version ${version}, posterior mean log w: ${means}`);
  }

  for (let iteration = 0; iteration < args.iterations; iteration += 1) {
    const { result, progressEvents } = await propose(client, metadata, { session_id: id, acquisition: "ACQUISITION_MAX_INFO", top_k: 2 });
    check(result.proposals.length === 2, "two proposals");
    check(progressEvents > 0, "progress events streamed");
    const best = result.proposals[0];
    console.log(`proposal ${iteration + 1}: ${best.environment_id} score ${best.score.toFixed(3)} ± ${best.standard_error.toFixed(3)}`);
    const answer = await call(client, metadata, "UpdateBelief", {
      session_id: id,
      proxy: proxyFor(trueWeights),
      environments: [{ environment_id: best.environment_id }],
      request_id: `node-${id}-p${iteration}`,
      expected_version: version,
    });
    version = answer.version;
  }

  const evaluation = await call(client, metadata, "Evaluate", {
    session_id: id,
    weights: [{ label: "true reward", weights: proxyFor(trueWeights) }],
    num_posterior_samples: 4,
    num_deploy_tasks: 10,
  });
  for (const e of evaluation.evaluations) console.log(`evaluate ${e.label}: mean regret ${e.mean_regret.toFixed(4)}`);
  check(Math.abs(evaluation.evaluations[0].mean_regret) < 1e-4, "the true reward has no regret");

  // Deployment: the risk-averse plan of a designer's environment under the posterior's draws.
  const deployment = await call(client, metadata, "PlanDeployment", {
    session_id: id,
    environment: { environment_id: "env-0" },
    objective: { kind: "DEPLOY_OBJECTIVE_KIND_WORST_CASE" },
    num_samples: 8,
  });
  check(deployment.objective.baseline === "DEPLOY_BASELINE_OPTIMUM", "the default baseline is filled in");
  check(deployment.num_samples === 8 && deployment.version === version, "planned on this version's 8 draws");
  check(Number.isFinite(deployment.value), "the objective's value");
  if (deployment.solver === "exact") {
    // Relative to each draw's exact optimum no plan is better than 0 (an MPC's optimum is a local one).
    check(deployment.value <= 1e-6, `relative to each draw's optimum the worst case is <= 0, got ${deployment.value}`);
  }
  check(
    deployment.states.length % deployment.state_dim === 0 &&
      deployment.controls.length === (deployment.states.length / deployment.state_dim - 1) * deployment.control_dim,
    "H controls for H + 1 states",
  );
  check(features.every((f) => Number.isFinite(deployment.features[f])), "feature sums of the deployed plan");
  console.log(`deployment (${deployment.solver}): worst case ${deployment.value.toFixed(4)}`);
  check(deployment.objective.scale === "DEPLOY_SCALE_NONE", "the default scale is filled in");
  // The draws compared in units of the behaviour the designer approved, against that behaviour.
  const scaled = await call(client, metadata, "PlanDeployment", {
    session_id: id,
    environment: { environment_id: "env-0" },
    objective: {
      kind: "DEPLOY_OBJECTIVE_KIND_WORST_CASE",
      baseline: "DEPLOY_BASELINE_DESIGNER",
      scale: "DEPLOY_SCALE_DESIGNER",
    },
    num_samples: 8,
  });
  check(
    scaled.objective.scale === "DEPLOY_SCALE_DESIGNER" && scaled.objective.baseline === "DEPLOY_BASELINE_DESIGNER",
    "the designer's scale and baseline are echoed",
  );
  check(Number.isFinite(scaled.value) && features.every((f) => Number.isFinite(scaled.features[f])), "a scaled plan");
  console.log(`deployment, designer scale (${scaled.solver}): worst case ${scaled.value.toFixed(4)}`);
  try {
    await call(client, metadata, "PlanDeployment", {
      session_id: id,
      environment: { environment_id: "env-0" },
      objective: { kind: "DEPLOY_OBJECTIVE_KIND_BROIL", broil_lambda: 2 },
    });
    throw new Error("check failed: broil_lambda 2 was accepted");
  } catch (error) {
    check(error.code === grpc.status.INVALID_ARGUMENT, `expected INVALID_ARGUMENT, got ${error.code}`);
    check(fieldViolations(error).some(([field]) => field === "objective.broil_lambda"), "names objective.broil_lambda");
  }

  // The reward card a robot stack loads, and the samples it names by their sha256.
  const exported = await call(client, metadata, "ExportRewardCard", { session_id: id });
  const card = JSON.parse(exported.card_json);
  check(JSON.stringify(card.features) === JSON.stringify(features), "the card's features are the session's");
  const digest = crypto.createHash("sha256").update(exported.netcdf).digest("hex");
  check(digest === card.posterior.samples.sha256, "the netCDF is the file the card names");
  check(exported.netcdf_file_name === card.posterior.samples.file && exported.version === version, "card file and version");
  console.log(`reward card: ${features.length} features, samples ${exported.netcdf_file_name} (${exported.netcdf.length} bytes)`);

  const picture = await call(client, metadata, "Render", {
    session_id: id,
    environment: { environment_id: "env-0" },
    weights: [{ label: "w*", weights: proxyFor(trueWeights) }],
  });
  check(picture.png.subarray(1, 4).toString() === "PNG", "a PNG came back");

  const posterior = await call(client, metadata, "GetPosterior", { session_id: id });
  check(posterior.log_weights.length === posterior.num_chains * posterior.num_draws * features.length, "posterior shape");

  await call(client, metadata, "DeleteSession", { session_id: id });
  try {
    await call(client, metadata, "GetSession", { session_id: id });
    throw new Error("deleted session still visible");
  } catch (error) {
    check(error.code === grpc.status.NOT_FOUND, `NOT_FOUND after delete, got ${error.code}`);
  }
  console.log(`design loop ok (${args.world}, ${version} updates)`);
  client.close();
}

main().catch((error) => {
  console.error(`design loop failed: ${error.message || error}`);
  process.exit(1);
});
