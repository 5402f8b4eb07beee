#!/usr/bin/env bash
# Rebuild mvrender/studio/static/vendor/three.min.js: three.js and the two addons the studio uses
# (OrbitControls, TransformControls, RoomEnvironment), bundled into one minified ES module, from the npm registry.
# Run it only to change the version; the bundle and three.js's MIT licence are committed.
set -euo pipefail
THREE_VERSION=0.187.0
ESBUILD_VERSION=0.25.12
here="$(cd "$(dirname "$0")/.." && pwd)"
out="$here/mvrender/studio/static/vendor"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cd "$work"
npm init -y >/dev/null
npm install --silent "three@$THREE_VERSION" "esbuild@$ESBUILD_VERSION"
cat > entry.js <<'JS'
export * from "three";
export { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
export { TransformControls } from "three/examples/jsm/controls/TransformControls.js";
export { RoomEnvironment } from "three/examples/jsm/environments/RoomEnvironment.js";
JS
npx esbuild entry.js --bundle --minify --format=esm --legal-comments=none --outfile="$out/three.min.js"
{ echo "three.js $THREE_VERSION (https://threejs.org), bundled with OrbitControls, TransformControls and RoomEnvironment"
  echo; cat node_modules/three/LICENSE; } > "$out/THREE-LICENSE.txt"
echo "wrote $out/three.min.js"
