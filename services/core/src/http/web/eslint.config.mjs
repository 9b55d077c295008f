// ESLint's configuration for app.js (tests/js-lint.sh): the recommended rules, for a browser
// script of ES2022.
import js from "@eslint/js";
import globals from "globals";

export default [
  js.configs.recommended,
  { languageOptions: { ecmaVersion: 2022, sourceType: "script", globals: globals.browser } },
];
