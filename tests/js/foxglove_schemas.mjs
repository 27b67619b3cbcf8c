// Prints {"version": ..., "schemas": {Name: schema}} from npm @foxglove/schemas, so the tests
// can check armctl/data/foxglove/*.json are the official files, verbatim.
//   node tests/js/foxglove_schemas.mjs PoseInFrame SceneUpdate ...
import { createRequire } from "node:module";

const require = createRequire(import.meta.url);
const all = require("@foxglove/schemas/jsonschema");
const version = require("@foxglove/schemas/package.json").version;
const names = process.argv.slice(2);
const schemas = {};
for (const n of names) {
  if (!(n in all)) {
    process.stderr.write(`no schema ${n} in @foxglove/schemas ${version}\n`);
    process.exit(1);
  }
  schemas[n] = all[n];
}
process.stdout.write(JSON.stringify({ version, schemas }) + "\n");
