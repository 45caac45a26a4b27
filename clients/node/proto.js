// The ard.v1 package, loaded at run time from protos/ (no generated JavaScript), with the options
// both tools use: field names as in the .proto, enums as their names, 64-bit integers as numbers.
"use strict";

const path = require("path");
const grpc = require("@grpc/grpc-js");
const protoLoader = require("@grpc/proto-loader");

const PROTO_ROOT = path.join(__dirname, "..", "..", "protos");

// The grpc-js package object of ard.v1 as defined by `file` ("ard/v1/ard.proto" or "ard/v1/world.proto").
function loadArdV1(file) {
  const definition = protoLoader.loadSync(file, {
    includeDirs: [PROTO_ROOT],
    keepCase: true,
    longs: Number,
    enums: String,
    defaults: true,
    oneofs: true,
  });
  return grpc.loadPackageDefinition(definition).ard.v1;
}

module.exports = { loadArdV1 };
