// Validate a glTF 2.0 file with the Khronos validator: node gltf_validate.js VALIDATOR_DIR FILE
// prints the validator's report (JSON) on stdout.
const fs = require("fs");
const path = require("path");
const validator = require(path.resolve(process.argv[2], "node_modules", "gltf-validator"));
const file = process.argv[3];
validator.validateBytes(new Uint8Array(fs.readFileSync(file)), {
  uri: path.basename(file),
  maxIssues: 0,
  externalResourceFunction: (uri) => Promise.reject(new Error(`external resource ${uri}`)),
}).then((report) => {
  process.stdout.write(JSON.stringify(report, null, 1));
}).catch((err) => {
  process.stderr.write(`gltf_validate: ${err}\n`);
  process.exit(1);
});
