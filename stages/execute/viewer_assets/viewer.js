/* gmmloco replay viewer: draws one rollout (the JSON in #gmmloco-data, written by stages/execute/replay.py)
 * with three.js (the global THREE of the inlined bundle). MuJoCo's frame: z up, metres.
 *
 * URL hash (all optional): #frame=N or #t=SECONDS (start there, paused), view=overview (the whole scene
 * instead of following the robot), plans=all (draw every replan), speed=2, play=1 (play even with a frame
 * given).
 * window.gmmlocoViewer is the page's handle for scripts and tests (frame, setFrame, robotPosition, ...). */
(function () {
  "use strict";

  const hook = (window.gmmlocoViewer = { ready: false, renders: 0 });

  function fail(message) {
    const el = document.getElementById("error");
    el.textContent = message;
    el.style.display = "block";
    throw new Error(message);
  }
  if (typeof THREE === "undefined") fail("three.js did not load");

  // ---- data ------------------------------------------------------------------------------------
  const DATA = JSON.parse(document.getElementById("gmmloco-data").textContent);
  const TYPES = { u8: Uint8Array, u16: Uint16Array, u32: Uint32Array, i32: Int32Array };

  function decode(a) {
    const bin = atob(a.data);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    const T = TYPES[a.dtype];
    const v = new T(bytes.buffer, 0, bytes.byteLength / T.BYTES_PER_ELEMENT);
    if (!a.scale) return v;
    const d = a.scale.length;
    const out = new Float32Array(v.length);
    for (let i = 0; i < v.length; i++) out[i] = a.offset[i % d] + a.scale[i % d] * v[i];
    return out;
  }

  const N = DATA.frames;
  const time = decode(DATA.time);
  const B = DATA.bodies.length;
  const bodyPos = decode(DATA.pose.pos); // [N, B, 3]
  const bodyQuat = decode(DATA.pose.quat); // [N, B, 4] w x y z
  const goalIndex = decode(DATA.goal_index);
  const planIndex = decode(DATA.plan_index);
  const P = DATA.plans;
  const planBase = P.count ? decode(P.base) : null; // [R, T, 3]
  const planFeet = P.count ? decode(P.feet) : null; // [R, T*4, 3]
  const planContact = P.count ? decode(P.contact) : null; // [R, T, 4]

  // ---- renderer, scene, camera -------------------------------------------------------------------
  THREE.Object3D.DEFAULT_UP.set(0, 0, 1);
  const srgb = (c) => new THREE.Color().setRGB(c[0], c[1], c[2], THREE.SRGBColorSpace);
  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(window.devicePixelRatio);
  renderer.setSize(window.innerWidth, window.innerHeight);
  renderer.shadowMap.enabled = true;
  document.getElementById("view").appendChild(renderer.domElement);

  const scene = new THREE.Scene();
  scene.background = (function () {
    // MuJoCo's menagerie skybox: a gradient from (.3 .5 .7) to black
    const c = document.createElement("canvas");
    c.width = 2;
    c.height = 256;
    const g = c.getContext("2d");
    const grad = g.createLinearGradient(0, 0, 0, 256);
    grad.addColorStop(0, "#4d80b3");
    grad.addColorStop(1, "#0d1620");
    g.fillStyle = grad;
    g.fillRect(0, 0, 2, 256);
    const t = new THREE.CanvasTexture(c);
    t.colorSpace = THREE.SRGBColorSpace;
    return t;
  })();

  scene.add(new THREE.HemisphereLight(0xdfe8ff, 0x303840, 1.6));
  const sun = new THREE.DirectionalLight(0xffffff, 2.2);
  sun.castShadow = true;
  sun.shadow.mapSize.set(1024, 1024);
  Object.assign(sun.shadow.camera, { left: -2.5, right: 2.5, top: 2.5, bottom: -2.5, near: 0.1, far: 20 });
  sun.shadow.bias = -0.0005;
  scene.add(sun, sun.target);

  // ---- the scene's extent (floor, overview camera) -------------------------------------------------
  const bounds = new THREE.Box3();
  for (let i = 0; i < N; i++) bounds.expandByPoint(new THREE.Vector3(bodyPos[i * B * 3], bodyPos[i * B * 3 + 1], 0));
  const S = DATA.scene;
  for (const g of S.goals) bounds.expandByPoint(new THREE.Vector3(g[0], g[1], 0));
  const shapeRadius = (o) => (o.type === "Circle" ? o.radius : 0.5 * Math.hypot(o.size_x, o.size_y));
  for (const o of S.obstacles.concat(S.holes)) {
    const r = shapeRadius(o);
    bounds.expandByPoint(new THREE.Vector3(o.x - r, o.y - r, 0));
    bounds.expandByPoint(new THREE.Vector3(o.x + r, o.y + r, 0));
  }
  const center = bounds.getCenter(new THREE.Vector3());
  const extent = Math.max(bounds.max.x - bounds.min.x, bounds.max.y - bounds.min.y, 1.0);

  // floor: MuJoCo's checker (.2 .3 .4 / .1 .2 .3), 0.5 m squares, with grid marks
  (function floor() {
    const c = document.createElement("canvas");
    c.width = c.height = 256;
    const g = c.getContext("2d");
    for (let i = 0; i < 2; i++)
      for (let j = 0; j < 2; j++) {
        g.fillStyle = (i + j) % 2 ? "#1a334d" : "#334d66";
        g.fillRect(i * 128, j * 128, 128, 128);
      }
    g.strokeStyle = "rgba(204,204,204,0.35)";
    g.lineWidth = 2;
    g.strokeRect(0, 0, 256, 256);
    const tex = new THREE.CanvasTexture(c);
    tex.colorSpace = THREE.SRGBColorSpace;
    tex.wrapS = tex.wrapT = THREE.RepeatWrapping;
    tex.anisotropy = 4;
    const size = Math.ceil(extent + 8);
    tex.repeat.set(size, size);
    const plane = new THREE.Mesh(new THREE.PlaneGeometry(size, size),
      new THREE.MeshStandardMaterial({ map: tex, roughness: 0.9, metalness: 0.0 }));
    plane.position.set(Math.round(center.x), Math.round(center.y), 0);
    plane.receiveShadow = true;
    scene.add(plane);
  })();

  // ---- obstacles, holes, goals -------------------------------------------------------------------
  const H = S.obstacle_height;
  const obstacleMat = new THREE.MeshStandardMaterial({ color: srgb(S.colors.obstacle), roughness: 0.7 });
  const obstacleMeshes = [];
  for (const o of S.obstacles) {
    let geo;
    if (o.type === "Circle") geo = new THREE.CylinderGeometry(o.radius, o.radius, H, 48).rotateX(Math.PI / 2);
    else geo = new THREE.BoxGeometry(o.size_x, o.size_y, H);
    const m = new THREE.Mesh(geo, obstacleMat);
    m.position.set(o.x, o.y, H / 2);
    if (o.type !== "Circle") m.rotation.z = o.yaw;
    m.castShadow = m.receiveShadow = true;
    scene.add(m);
    obstacleMeshes.push(m);
  }
  // moving obstacles: their centres at every frame [N, M, 2]
  const moving = S.moving ? S.moving.index : [];
  const movingXY = S.moving ? decode(S.moving.xy) : null;
  function placeObstacles(i) {
    for (let k = 0; k < moving.length; k++) {
      const o = (i * moving.length + k) * 2;
      obstacleMeshes[moving[k]].position.set(movingXY[o], movingXY[o + 1], H / 2);
    }
  }
  const flat = (color, opacity, z) => {
    const mat = new THREE.MeshStandardMaterial({ color: srgb(color), transparent: opacity < 1, opacity, roughness: 0.8,
      polygonOffset: true, polygonOffsetFactor: -1 - z, polygonOffsetUnits: -1 - z });
    return mat;
  };
  const holeMat = flat(S.colors.hole, S.colors.hole[3], 1);
  for (const o of S.holes) {
    const geo = o.type === "Circle" ? new THREE.CircleGeometry(o.radius, 48) : new THREE.PlaneGeometry(o.size_x, o.size_y);
    const m = new THREE.Mesh(geo, holeMat);
    m.position.set(o.x, o.y, 0.001);
    if (o.type !== "Circle") m.rotation.z = o.yaw;
    m.receiveShadow = true;
    scene.add(m);
  }
  function label(text) {
    const c = document.createElement("canvas");
    c.width = c.height = 64;
    const g = c.getContext("2d");
    g.font = "bold 44px sans-serif";
    g.textAlign = "center";
    g.textBaseline = "middle";
    g.lineWidth = 6;
    g.strokeStyle = "#000";
    g.strokeText(text, 32, 34);
    g.fillStyle = "#fff";
    g.fillText(text, 32, 34);
    const tex = new THREE.CanvasTexture(c);
    tex.colorSpace = THREE.SRGBColorSpace;
    const s = new THREE.Sprite(new THREE.SpriteMaterial({ map: tex, depthTest: false }));
    s.scale.set(0.18, 0.18, 1);
    return s;
  }
  const goalMat = flat(S.colors.goal, 0.85, 2);
  const goalGeo = new THREE.CircleGeometry(0.08, 40);
  S.goals.forEach((g, i) => {
    const m = new THREE.Mesh(goalGeo, goalMat);
    m.position.set(g[0], g[1], 0.002);
    scene.add(m);
    const l = label(String(i));
    l.position.set(g[0], g[1], 0.22);
    scene.add(l);
  });
  const ring = new THREE.Mesh(new THREE.RingGeometry(0.1, 0.135, 48), flat([0.6, 1.0, 0.6], 1.0, 3));
  ring.position.z = 0.003;
  ring.visible = false;
  scene.add(ring);

  // ---- the robot -----------------------------------------------------------------------------------
  const meshGeos = DATA.meshes.map((m) => {
    const geo = new THREE.BufferGeometry();
    geo.setAttribute("position", new THREE.BufferAttribute(decode(m.v), 3));
    geo.setIndex(new THREE.BufferAttribute(decode(m.f), 1));
    geo.computeVertexNormals();
    return geo;
  });
  const mats = new Map();
  const matFor = (rgba) => {
    const key = rgba.join(",");
    if (!mats.has(key))
      mats.set(key, new THREE.MeshStandardMaterial({ color: srgb(rgba), roughness: 0.45, metalness: 0.15,
        transparent: rgba[3] < 1, opacity: rgba[3] }));
    return mats.get(key);
  };
  const robot = new THREE.Group();
  const bodies = DATA.bodies.map((b) => {
    const g = new THREE.Group();
    g.name = b.name;
    for (const geom of b.geoms) {
      const m = new THREE.Mesh(meshGeos[geom.mesh], matFor(geom.rgba));
      m.position.fromArray(geom.pos);
      m.quaternion.set(geom.quat[1], geom.quat[2], geom.quat[3], geom.quat[0]);
      m.castShadow = m.receiveShadow = true;
      g.add(m);
    }
    robot.add(g);
    return g;
  });
  scene.add(robot);

  // ---- paths: executed base, plans, footholds, replan points ------------------------------------------
  const trail = new Float32Array(N * 3);
  for (let i = 0; i < N; i++) for (let k = 0; k < 3; k++) trail[i * 3 + k] = bodyPos[i * B * 3 + k];
  const trailGeo = new THREE.BufferGeometry();
  trailGeo.setAttribute("position", new THREE.BufferAttribute(trail, 3));
  const trailLine = new THREE.Line(trailGeo, new THREE.LineBasicMaterial({ color: 0xff8c1a }));
  scene.add(trailLine);

  const planSteps = P.count ? P.steps : 0;
  const planLines = [];
  const planPoints = (r) => {
    const pts = [];
    for (let t = 0; t < planSteps; t++) {
      const o = (r * planSteps + t) * 3;
      pts.push(new THREE.Vector3(planBase[o], planBase[o + 1], planBase[o + 2]));
    }
    return pts;
  };
  const otherPlanMat = new THREE.LineBasicMaterial({ color: 0x9aa7b8, transparent: true, opacity: 0.7 });
  for (let r = 0; r < P.count; r++) {
    const l = new THREE.Line(new THREE.BufferGeometry().setFromPoints(planPoints(r)), otherPlanMat);
    l.visible = false;
    scene.add(l);
    planLines.push(l);
  }
  const activeMat = new THREE.MeshStandardMaterial({ color: 0x3a66ff, roughness: 0.5, emissive: 0x0a1a55 });
  const tubes = new Map();
  let activeTube = null;
  function tubeFor(r) {
    if (!tubes.has(r)) {
      const pts = planPoints(r);
      const geo = pts.length > 1
        ? new THREE.TubeGeometry(new THREE.CatmullRomCurve3(pts), Math.max(8, 2 * pts.length), 0.012, 8, false)
        : new THREE.SphereGeometry(0.02);
      const m = new THREE.Mesh(geo, activeMat);
      m.castShadow = true;
      tubes.set(r, m);
    }
    return tubes.get(r);
  }
  const footGeo = new THREE.SphereGeometry(0.014, 10, 8);
  const feet = new THREE.InstancedMesh(footGeo, new THREE.MeshStandardMaterial({ color: 0xffd21a, roughness: 0.4 }),
    Math.max(1, planSteps * 4));
  feet.count = 0;
  scene.add(feet);
  const replanAt = P.count ? P.active_step.slice(1) : [];
  const marks = new THREE.InstancedMesh(new THREE.SphereGeometry(0.013, 12, 10),
    new THREE.MeshStandardMaterial({ color: 0xf2f2f2, roughness: 0.6 }), Math.max(1, replanAt.length));
  marks.count = 0;
  const tmp = new THREE.Object3D();
  replanAt.forEach((k, j) => {
    const i = Math.min(Math.max(k, 0), N - 1);
    tmp.position.set(trail[i * 3], trail[i * 3 + 1], trail[i * 3 + 2]);
    tmp.updateMatrix();
    marks.setMatrixAt(j, tmp.matrix);
  });
  scene.add(marks);

  let shownPlan = -1;
  function showPlan(r) {
    if (r === shownPlan || !P.count) return;
    if (activeTube) scene.remove(activeTube);
    activeTube = tubeFor(r);
    scene.add(activeTube);
    let n = 0;
    for (let t = 0; t < planSteps; t++)
      for (let f = 0; f < 4; f++) {
        if (!planContact[(r * planSteps + t) * 4 + f]) continue;
        const o = ((r * planSteps + t) * 4 + f) * 3;
        if (t > 0 && planContact[(r * planSteps + t - 1) * 4 + f]) continue; // one dot per touchdown
        tmp.position.set(planFeet[o], planFeet[o + 1], planFeet[o + 2]);
        tmp.updateMatrix();
        feet.setMatrixAt(n++, tmp.matrix);
      }
    feet.count = n;
    feet.instanceMatrix.needsUpdate = true;
    shownPlan = r;
    updatePlanLines();
  }
  function updatePlanLines() {
    const all = document.getElementById("allplans").checked;
    planLines.forEach((l, r) => (l.visible = all && r !== shownPlan));
  }

  // ---- camera ----------------------------------------------------------------------------------
  const camera = new THREE.PerspectiveCamera(45, window.innerWidth / window.innerHeight, 0.02, 200);
  const controls = new THREE.OrbitControls(camera, renderer.domElement);
  controls.enableDamping = false;
  controls.maxPolarAngle = Math.PI * 0.49;

  // ---- state, HUD, controls ---------------------------------------------------------------------
  const params = new URLSearchParams(window.location.hash.replace(/^#/, ""));
  const slider = document.getElementById("slider");
  const playBtn = document.getElementById("play");
  const speedSel = document.getElementById("speed");
  const followBox = document.getElementById("follow");
  slider.max = String(N - 1);
  let frame = 0;
  let simT = 0; // seconds since the start, while playing
  let playing = true;
  let dirty = true; // the picture is out of date
  const basePos = (i) => new THREE.Vector3(trail[i * 3], trail[i * 3 + 1], trail[i * 3 + 2]);
  let followed = basePos(0);

  const M = DATA.metrics;
  document.getElementById("title").textContent = (DATA.title || DATA.scenario || "gmmloco replay") + " (" + DATA.mode + ")";
  const summary = [];
  if (M.goals_total !== undefined)
    summary.push("goals visited " + (M.goals_visited ?? M.goals_reached) + " of " + M.goals_total);
  if (M.replans !== undefined) summary.push(M.replans + " replans");
  if (M.collisions !== undefined) summary.push(M.collisions + " collisions");
  if (M.step_obstacle_contacts !== undefined) summary.push(M.step_obstacle_contacts + " steps in holes");
  if (M.fell) summary.push("FELL");
  document.getElementById("summary").textContent = summary.join(", ");
  document.title = document.getElementById("title").textContent + " - gmmloco replay";

  function applyFrame(i) {
    placeObstacles(i);
    for (let b = 0; b < B; b++) {
      const o = i * B + b;
      bodies[b].position.set(bodyPos[o * 3], bodyPos[o * 3 + 1], bodyPos[o * 3 + 2]);
      bodies[b].quaternion.set(bodyQuat[o * 4 + 1], bodyQuat[o * 4 + 2], bodyQuat[o * 4 + 3], bodyQuat[o * 4]).normalize();
    }
    trailGeo.setDrawRange(0, i + 1);
    let m = 0;
    while (m < replanAt.length && replanAt[m] <= i) m++;
    marks.count = m;
    const gi = goalIndex[i];
    ring.visible = S.goals.length > 0 && gi >= 0 && gi < S.goals.length;
    if (ring.visible) ring.position.set(S.goals[gi][0], S.goals[gi][1], 0.003);
    showPlan(planIndex[i]);
    const base = basePos(i);
    if (followBox.checked) {
      const d = base.clone().sub(followed);
      d.z = 0;
      camera.position.add(d);
      controls.target.add(d);
    }
    followed = base;
    sun.position.set(base.x + 2, base.y - 1.5, 4);
    sun.target.position.set(base.x, base.y, 0);
    const r = planIndex[i];
    document.getElementById("status").textContent = "next goal " + (S.goals.length ? gi : "-") +
      (P.count ? ", plan " + (r + 1) + " of " + P.count + " (active from step " + P.active_step[r] + ")" : "");
    document.getElementById("clock").textContent = "t " + time[i].toFixed(2) + " / " + time[N - 1].toFixed(2) +
      " s, step " + i;
  }

  function setFrame(i, keepClock) {
    frame = Math.min(Math.max(Math.round(i), 0), N - 1);
    if (!keepClock) simT = time[frame] - time[0];
    slider.value = String(frame);
    applyFrame(frame);
    dirty = true;
  }
  function setPlaying(p) {
    if (p && frame >= N - 1) setFrame(0);
    playing = p;
    playBtn.textContent = p ? "pause" : "play";
  }

  playBtn.addEventListener("click", () => setPlaying(!playing));
  slider.addEventListener("input", () => setFrame(Number(slider.value)));
  document.getElementById("allplans").addEventListener("change", () => { updatePlanLines(); dirty = true; });
  controls.addEventListener("change", () => (dirty = true));
  window.addEventListener("keydown", (e) => {
    const tag = e.target && e.target.tagName;
    if (tag === "SELECT" || (e.key === " " && tag === "BUTTON")) return; // the control's own key
    if (e.key === " ") setPlaying(!playing);
    else if (e.key === "ArrowRight") setFrame(frame + 1);
    else if (e.key === "ArrowLeft") setFrame(frame - 1);
    else if (e.key === "Home") setFrame(0);
    else if (e.key === "End") setFrame(N - 1);
    else return;
    e.preventDefault();
  });
  window.addEventListener("resize", () => {
    camera.aspect = window.innerWidth / window.innerHeight;
    camera.updateProjectionMatrix();
    renderer.setSize(window.innerWidth, window.innerHeight);
    dirty = true;
  });

  // the start: the hash's frame (paused) or step 0 (playing); the camera behind the robot or over the scene
  let start = 0;
  if (params.has("frame")) start = Number(params.get("frame"));
  else if (params.has("t")) {
    const t = Number(params.get("t")) + time[0]; // the nearest step
    while (start < N - 1 && Math.abs(time[start + 1] - t) <= Math.abs(time[start] - t)) start++;
  }
  if (!Number.isFinite(start)) start = 0;
  if (start < 0) start += N; // frame=-1: the last step
  if (params.has("speed")) speedSel.value = params.get("speed");
  document.getElementById("allplans").checked = params.get("plans") === "all";
  const overview = params.get("view") === "overview";
  followBox.checked = !overview;
  const b0 = basePos(Math.min(Math.max(Math.round(start), 0), N - 1));
  if (overview) {
    controls.target.set(center.x, center.y, 0);
    camera.position.set(center.x, center.y - 0.6 * extent - 0.7, 0.7 * extent + 0.9);
  } else {
    controls.target.set(b0.x, b0.y, 0.2);
    camera.position.set(b0.x + 1.6, b0.y - 2.2, 1.5);
  }
  followed = b0;
  controls.update();
  setFrame(start);
  setPlaying(!(params.has("frame") || params.has("t")) || params.get("play") === "1");

  // draw only when something changed (a step, the camera, a checkbox, the window): idle pages cost nothing
  let last = performance.now();
  function render() {
    renderer.render(scene, camera);
    hook.renders++;
    dirty = false;
  }
  function tick(now) {
    const dtWall = Math.min(0.1, Math.max(0, (now - last) / 1000));
    last = now;
    if (playing) {
      simT += dtWall * Number(speedSel.value);
      let i = frame;
      while (i < N - 1 && time[i + 1] - time[0] <= simT + 1e-9) i++;
      if (i !== frame) setFrame(i, true);
      if (frame >= N - 1) setPlaying(false);
    }
    if (dirty) render();
    requestAnimationFrame(tick);
  }

  // the handle for scripts and tests
  Object.defineProperties(hook, { // live values (Object.assign would copy them once)
    frame: { get: () => frame, enumerable: true },
    playing: { get: () => playing, enumerable: true },
  });
  Object.assign(hook, {
    frames: N,
    setFrame: (i) => { setFrame(i); render(); },
    play: () => setPlaying(true),
    pause: () => setPlaying(false),
    time: (i) => time[i ?? frame],
    robotPosition: () => bodies[0].getWorldPosition(new THREE.Vector3()).toArray(),
    obstaclePosition: (k) => obstacleMeshes[k].position.toArray(),
    robotScreenBox: () => {
      // the robot's bounding box in CSS pixels of the page
      robot.updateMatrixWorld(true);
      const box = new THREE.Box3().setFromObject(robot);
      const r = renderer.domElement.getBoundingClientRect();
      let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
      for (let k = 0; k < 8; k++) {
        const p = new THREE.Vector3(k & 1 ? box.max.x : box.min.x, k & 2 ? box.max.y : box.min.y,
          k & 4 ? box.max.z : box.min.z).project(camera);
        const x = r.left + (p.x + 1) / 2 * r.width, y = r.top + (1 - p.y) / 2 * r.height;
        x0 = Math.min(x0, x); y0 = Math.min(y0, y); x1 = Math.max(x1, x); y1 = Math.max(y1, y);
      }
      return { x0, y0, x1, y1 };
    },
    setRobotVisible: (v) => { robot.visible = !!v; render(); },
    activePlan: () => shownPlan,
    meshTriangles: () => meshGeos.reduce((n, g) => n + g.index.count / 3, 0),
  });
  render();
  hook.ready = true;
  requestAnimationFrame(tick);
})();
