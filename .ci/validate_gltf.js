// Validate GLB files with the Khronos glTF validator: one line per file,
// exit 1 if any has an error or a warning. Usage: node validate_gltf.js FILE...
const fs = require("fs");
const path = require("path");
const validator = require("gltf-validator");

async function main(files) {
  let bad = 0;
  for (const file of files) {
    const report = await validator.validateBytes(new Uint8Array(fs.readFileSync(file)), {
      uri: path.basename(file),
      maxIssues: 50,
    });
    const n = report.issues;
    console.log(`${file}: errors ${n.numErrors}, warnings ${n.numWarnings}, ` +
                `infos ${n.numInfos}, hints ${n.numHints}`);
    for (const m of n.messages) {
      if (m.severity <= 1) console.log(`  ${m.code} ${m.pointer || ""}: ${m.message}`);
    }
    if (n.numErrors || n.numWarnings) bad += 1;
  }
  process.exit(bad ? 1 : 0);
}

main(process.argv.slice(2)).catch((e) => { console.error(String(e)); process.exit(2); });
