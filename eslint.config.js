// ESLint's flat config for the map page's JavaScript (`make lint-js`): plain ES modules run by the
// browser as they are (no bundler), so browser globals only, and no Node in them.
'use strict';

const js = require('@eslint/js');
const globals = require('globals');

module.exports = [
  { ignores: ['node_modules/', '.venv/', '.venv-*/', 'out/', 'build/', 'dist/'] },
  {
    files: ['app/map/static/**/*.js'],
    languageOptions: { ecmaVersion: 2022, sourceType: 'module', globals: { ...globals.browser } },
    linterOptions: { reportUnusedDisableDirectives: 'error' },
    rules: {
      ...js.configs.recommended.rules,
      eqeqeq: ['error', 'always'],
      'no-var': 'error',
      'prefer-const': ['error', { destructuring: 'all' }],
      'no-shadow': ['error', { builtinGlobals: false }],
      'no-implicit-coercion': ['error', { allow: ['+'] }],
      // a hook for the benchmark or the tests goes through instrument.js (?instrument=1), never a global
      'no-restricted-properties': ['error',
        { object: 'window', property: 'roadaheadMap', message: 'only instrument.js exposes the page (?instrument=1)' }],
    },
  },
  {
    files: ['app/map/static/instrument.js'],
    rules: { 'no-restricted-properties': 'off' },
  },
  {
    files: ['eslint.config.js'],
    languageOptions: { ecmaVersion: 2022, sourceType: 'commonjs', globals: { ...globals.node } },
    rules: { ...js.configs.recommended.rules },
  },
];
