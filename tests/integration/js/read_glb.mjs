// Read a GLB with three.js's GLTFLoader in node and print what it found.
// Usage: node tests/js/read_glb.mjs THREE_DIR FILE
// THREE_DIR is the installed `three` package (e.g. .ci/node/node_modules/three).
// Prints one JSON object: the first mesh's geometry attributes (name ->
// {count, itemSize}), its index count, whether the material is flat
// shaded and whether it has a base-colour map; exits 1 when parsing fails.
import { readFile } from "node:fs/promises";
import { join } from "node:path";
import { pathToFileURL } from "node:url";

const [threeDir, file] = process.argv.slice(2);
if (!threeDir || !file) {
  console.error("usage: node read_glb.mjs THREE_DIR FILE");
  process.exit(2);
}

// Node has no DOM: the loader decodes images with createImageBitmap when
// it exists (fetching the image's blob: URL), so a stub that only reads the
// blob stands in for the decoder; the geometry is what is checked.
globalThis.self = globalThis;
globalThis.createImageBitmap = async (blob) => {
  const bytes = new Uint8Array(await blob.arrayBuffer());
  return { width: 1, height: 1, byteLength: bytes.length, close() {} };
};

const { GLTFLoader } = await import(
  pathToFileURL(join(threeDir, "examples", "jsm", "loaders", "GLTFLoader.js")).href);

const data = await readFile(file);
const buffer = data.buffer.slice(data.byteOffset, data.byteOffset + data.byteLength);
new GLTFLoader().parse(
  buffer, "",
  (gltf) => {
    let found = null;
    gltf.scene.traverse((object) => {
      if (object.isMesh && found === null) found = object;
    });
    if (found === null) {
      console.error("no mesh in the scene");
      process.exit(1);
    }
    const attributes = {};
    for (const [name, attribute] of Object.entries(found.geometry.attributes)) {
      attributes[name] = { count: attribute.count, itemSize: attribute.itemSize };
    }
    found.updateWorldMatrix(true, false);
    console.log(JSON.stringify({
      attributes,
      index: found.geometry.index ? found.geometry.index.count : null,
      flatShading: Boolean(found.material.flatShading),
      map: Boolean(found.material.map),
      position: found.position.toArray(),
      worldTranslation: found.matrixWorld.elements.slice(12, 15),
    }));
  },
  (error) => {
    console.error(`GLTFLoader: ${error && error.message ? error.message : error}`);
    process.exit(1);
  },
);
