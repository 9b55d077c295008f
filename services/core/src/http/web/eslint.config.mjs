// ESLint's configuration for the web interface's modules (tests/js-lint.sh): the recommended
// rules, for browser modules of ES2022.
import js from "@eslint/js";
import globals from "globals";

export default [
  js.configs.recommended,
  { languageOptions: { ecmaVersion: 2022, sourceType: "module", globals: globals.browser } },
];
