// The page's linter: typescript-eslint's recommended rules over the hand-written sources (the
// generated stubs in src/gen are the generator's).
import tseslint from "typescript-eslint";

export default tseslint.config(
  { ignores: ["src/gen/**", "dist/**", "dist-tests/**", "node_modules/**", "tests/e2e/**"] },
  ...tseslint.configs.recommended,
  {
    rules: {
      "@typescript-eslint/no-unused-vars": ["error", { argsIgnorePattern: "^_" }],
    },
  },
);
