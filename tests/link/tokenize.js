// Compile a PBASIC file with Parallax's tokenizer; print one JSON object on stdout.
// Usage: node tests/link/tokenize.js FILE.bs2
'use strict';
const fs = require('fs');
let tokenizer;
try {
  tokenizer = require('pbasic-tokenizer');
} catch (err) {
  console.log(JSON.stringify({ missing: String(err.message) }));
  process.exit(0);
}
const source = fs.readFileSync(process.argv[2], 'latin1');
const r = tokenizer.compile(source, false);
// EEPROMFlags: bit 7 = byte in use; bits 0..6 = 1 or 2 for DATA, 3 for program.
let program = 0;
let data = 0;
for (let i = 0; i < r.EEPROMFlags.length; i++) {
  const f = r.EEPROMFlags[i];
  if (!(f & 0x80)) continue;
  const kind = f & 0x7f;
  if (kind === 3) program++;
  else if (kind === 1 || kind === 2) data++;
}
console.log(JSON.stringify({
  succeeded: !!r.Succeeded,
  error: r.Error ? String(r.Error.raw || r.Error) : '',
  errorStart: r.ErrorStart,
  module: r.TargetModuleName,
  language: r.LanguageVersion,
  varCounts: r.VarCounts,
  programBytes: program,
  dataBytes: data,
  tokenizerVersion: tokenizer.version(),
}));
