// The one WebXR session (immersive-vr): the left camera's image to the left eye and the right
// camera's to the right (a WebGL base layer with one video texture per eye), the HUD canvas
// blended on top in each eye, and the viewer pose handed to head tracking every frame (the
// caller steers the PTU from it, rate-limited and within the limits). A controller's A/X
// button (xr-standard button 4) resets the heading. Ending the session (from the headset,
// the page or the browser) calls onEnd, which stops head tracking.
//
// startXrSession({videos, hud, onPose, onResetHeading, onEnd}) -> XRSession
// session.__rig exposes {frames, eyeFrames, hudFrames, probe} for tests: probe(gl, viewport, eye) runs after each
// eye is drawn, inside the frame (the only time the layer's pixels can be read).

const RESET_BUTTON = 4; // xr-standard: A on the right controller, X on the left

const VS = "attribute vec2 p; varying vec2 uv; void main(){ uv = vec2(p.x*0.5+0.5, 0.5-p.y*0.5); gl_Position = vec4(p,0.,1.); }";
const FS = "precision mediump float; varying vec2 uv; uniform sampler2D t; void main(){ gl_FragColor = texture2D(t, uv); }";

function program(gl) {
  const prog = gl.createProgram();
  for (const [type, src] of [[gl.VERTEX_SHADER, VS], [gl.FRAGMENT_SHADER, FS]]) {
    const s = gl.createShader(type); gl.shaderSource(s, src); gl.compileShader(s); gl.attachShader(prog, s);
  }
  gl.linkProgram(prog); gl.useProgram(prog);
  gl.bindBuffer(gl.ARRAY_BUFFER, gl.createBuffer());
  gl.bufferData(gl.ARRAY_BUFFER, new Float32Array([-1, -1, 1, -1, -1, 1, 1, 1]), gl.STATIC_DRAW);
  const loc = gl.getAttribLocation(prog, "p");
  gl.enableVertexAttribArray(loc); gl.vertexAttribPointer(loc, 2, gl.FLOAT, false, 0, 0);
}

function texture(gl) {
  const t = gl.createTexture(); gl.bindTexture(gl.TEXTURE_2D, t);
  for (const [k, v] of [[gl.TEXTURE_MIN_FILTER, gl.LINEAR], [gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE], [gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE]]) gl.texParameteri(gl.TEXTURE_2D, k, v);
  return t;
}

function resetPressed(session, prev) {
  let down = false;
  for (const src of session.inputSources || []) if (src.gamepad?.buttons?.[RESET_BUTTON]?.pressed) down = true;
  return { edge: down && !prev, down };
}

export async function startXrSession({ videos, hud, onPose, onResetHeading, onEnd }) {
  const session = await navigator.xr.requestSession("immersive-vr");
  const canvas = document.createElement("canvas");
  const gl = canvas.getContext("webgl", { xrCompatible: true });
  await gl.makeXRCompatible?.();
  session.updateRenderState({ baseLayer: new XRWebGLLayer(session, gl) });
  const space = await session.requestReferenceSpace("local");
  program(gl);
  const textures = [texture(gl), texture(gl), texture(gl)]; // left eye, right eye, HUD
  const upload = (i, source) => { gl.bindTexture(gl.TEXTURE_2D, textures[i]); gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, gl.RGBA, gl.UNSIGNED_BYTE, source); };
  gl.blendFunc(gl.SRC_ALPHA, gl.ONE_MINUS_SRC_ALPHA);
  const rig = { frames: 0, hudFrames: 0, eyeFrames: { left: 0, right: 0 }, probe: null };
  session.__rig = rig;
  let resetDown = false;
  const onFrame = (_, frame) => {
    session.requestAnimationFrame(onFrame);
    const pose = frame.getViewerPose(space);
    if (!pose) return;
    onPose?.(pose.transform.orientation);
    const r = resetPressed(session, resetDown);
    resetDown = r.down;
    if (r.edge) onResetHeading?.();
    const layer = session.renderState.baseLayer;
    gl.bindFramebuffer(gl.FRAMEBUFFER, layer.framebuffer);
    videos.forEach((v, i) => v.videoWidth && upload(i, v));
    const withHud = hud && hud.width > 0;
    if (withHud) upload(2, hud);
    for (const view of pose.views) {
      const eye = view.eye === "right" ? "right" : "left";
      const vp = layer.getViewport(view);
      gl.viewport(vp.x, vp.y, vp.width, vp.height);
      gl.disable(gl.BLEND);
      gl.bindTexture(gl.TEXTURE_2D, textures[eye === "right" ? 1 : 0]);
      gl.drawArrays(gl.TRIANGLE_STRIP, 0, 4);
      if (videos[eye === "right" ? 1 : 0].videoWidth) rig.eyeFrames[eye]++;
      rig.probe?.(gl, vp, eye); // the eye's camera image, before the HUD covers a corner
      if (withHud) { gl.enable(gl.BLEND); gl.bindTexture(gl.TEXTURE_2D, textures[2]); gl.drawArrays(gl.TRIANGLE_STRIP, 0, 4); rig.hudFrames++; }
    }
    rig.frames++;
  };
  session.requestAnimationFrame(onFrame);
  session.addEventListener("end", () => onEnd?.());
  return session;
}
