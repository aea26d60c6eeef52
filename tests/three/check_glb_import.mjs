// Loads mocapdb's .glb exports with three.js's GLTFLoader (the pinned npm
// package beside this file, installed by scripts/install-three.sh; nothing
// is fetched at run time) in Node, plays the animation with an
// AnimationMixer, and checks each against what mocapdb computed: every
// joint a Bone named as the joint, the clip's duration and key count, and
// every joint's world position at every key, within a tolerance.
//
//   node tests/three/check_glb_import.mjs MANIFEST.json
//
// MANIFEST.json is the one tests/blender/check_glb_import.py reads
// (glTF metres, Y up). Exits 1 naming every failure.
import { readFileSync } from 'node:fs';
import * as THREE from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';

function load(path) {
  const b = readFileSync(path);
  const buffer = b.buffer.slice(b.byteOffset, b.byteOffset + b.byteLength);
  return new Promise((resolve, reject) => new GLTFLoader().parse(buffer, '', resolve, reject));
}

async function checkCase(c, tolerance) {
  const errors = [];
  const gltf = await load(c.glb);
  const scene = gltf.scene;
  const bones = [];
  for (const name of c.joints) {
    // GLTFLoader sanitises names for the animation system (PropertyBinding);
    // mocapdb's joint names survive it unchanged or this fails.
    const o = scene.getObjectByName(name);
    if (!o) errors.push('no node named ' + name);
    else if (!o.isBone) errors.push(name + ' is not a Bone (not a skin joint)');
    bones.push(o);
  }
  if (errors.length) return errors;
  if (gltf.animations.length !== 1) return [gltf.animations.length + ' animations, not 1'];
  const clip = gltf.animations[0];
  const times = c.times_s;
  const duration = times[times.length - 1] - times[0];
  if (Math.abs(clip.duration - duration) > 1e-4) errors.push('duration ' + clip.duration + ' s, expected ' + duration);
  for (const track of clip.tracks) {
    if (track.times.length !== times.length) {
      errors.push(track.name + ' has ' + track.times.length + ' keys, expected ' + times.length);
      break;
    }
  }
  const mixer = new THREE.AnimationMixer(scene);
  const action = mixer.clipAction(clip);
  action.setLoop(THREE.LoopOnce, 1);
  action.clampWhenFinished = true;
  action.play();
  let worst = 0, where = '';
  const p = new THREE.Vector3();
  for (let k = 0; k < times.length; ++k) {
    mixer.setTime(times[k]);
    scene.updateMatrixWorld(true);
    for (let j = 0; j < bones.length; ++j) {
      bones[j].getWorldPosition(p);
      const want = c.positions[k][j];
      const d = Math.hypot(p.x - want[0], p.y - want[1], p.z - want[2]);
      if (d > worst) { worst = d; where = 'key ' + k + ' (' + times[k].toFixed(4) + ' s) joint ' + c.joints[j]; }
    }
  }
  console.log('[three] ' + c.name + ': ' + bones.length + ' bones, ' + times.length + ' keys, ' +
    clip.duration.toFixed(3) + ' s, worst ' + worst.toPrecision(3) + ' m at ' + where);
  if (worst > tolerance) errors.push('joint positions off by ' + worst + ' m (> ' + tolerance + ') at ' + where);
  return errors;
}

const manifestPath = process.argv[2];
if (!manifestPath) {
  console.log('usage: node tests/three/check_glb_import.mjs MANIFEST.json');
  process.exit(2);
}
const manifest = JSON.parse(readFileSync(manifestPath, 'utf8'));
const failed = [];
for (const c of manifest.cases) {
  try {
    for (const e of await checkCase(c, manifest.tolerance_m)) failed.push(c.name + ': ' + e);
  } catch (e) {
    failed.push(c.name + ': GLTFLoader failed: ' + (e && e.message ? e.message : e));
  }
}
for (const f of failed) console.log('[three] FAIL ' + f);
if (failed.length) process.exit(1);
console.log('[three] all ' + manifest.cases.length + ' cases agree (three ' + THREE.REVISION + ')');
