// Validate a glTF/GLB file with the Khronos glTF-Validator.
// Usage: node .ci/validate_gltf.mjs FILE
// Prints the JSON report; exits 1 when the report has errors, 2 on misuse.
import { readFile } from "node:fs/promises";
import { createRequire } from "node:module";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";

const here = dirname(fileURLToPath(import.meta.url));
const require = createRequire(join(here, "node", "package.json"));
const validator = require("gltf-validator");

const file = process.argv[2];
if (!file) {
  console.error("usage: node validate_gltf.mjs FILE");
  process.exit(2);
}
let data;
try {
  data = new Uint8Array(await readFile(file));
} catch (err) {
  console.error(`cannot read ${file}: ${err.message}`);
  process.exit(2);
}
const report = await validator.validateBytes(data, {
  uri: file,
  maxIssues: 100,
  externalResourceFunction: (uri) =>
    readFile(join(dirname(file), decodeURIComponent(uri))).then((b) => new Uint8Array(b)),
});
console.log(JSON.stringify(report, null, 2));
process.exit(report.issues.numErrors > 0 ? 1 : 0);
