#!/usr/bin/env bash
# Rebuild three.min.js: three.js from the npm registry, cut down (esbuild tree-shaking) to the classes that
# viewer.js uses (every THREE.Name in it) plus OrbitControls, minified into one script that sets the global
# THREE. Run it after viewer.js starts using another three.js class; needs node and npm (network: the npm
# registry only). three.js is MIT licensed: three.LICENSE is its LICENSE file, kept beside the build.
set -euo pipefail
THREE_VERSION=0.187.0
ESBUILD_VERSION=0.28.2
here="$(cd "$(dirname "$0")" && pwd)"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cd "$work"
npm init -y >/dev/null
npm install --no-audit --no-fund --silent "three@$THREE_VERSION" "esbuild@$ESBUILD_VERSION"
names="$(grep -o 'THREE\.[A-Za-z0-9_]*' "$here/viewer.js" | sed 's/^THREE\.//' | sort -u | grep -vx OrbitControls |
  paste -sd, -)"
{
  echo "export { ${names//,/, } } from 'three';"
  echo "export { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';"
} > entry.js
npx esbuild entry.js --bundle --minify --format=iife --global-name=THREE --target=es2020 \
  --legal-comments=inline --outfile=three.min.js --log-level=warning
{
  echo "/* three.js r$(echo "$THREE_VERSION" | cut -d. -f2) (npm three@$THREE_VERSION, MIT, see three.LICENSE): $(echo "$names" | tr ',' ' ') OrbitControls */"
  cat three.min.js
} > "$here/three.min.js"
cp node_modules/three/LICENSE "$here/three.LICENSE"
echo "wrote $here/three.min.js ($(wc -c < "$here/three.min.js") bytes)"
