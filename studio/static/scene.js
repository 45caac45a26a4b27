// An environment's scene (scene.proto) drawn as SVG: shapes in order, moving shapes translated by
// their track at the time shown, trajectories as paths through their positions, and a marker at
// each trajectory's position at that time. The view box is the scene's view; the browser scales it
// to the drawing area keeping the aspect ratio (preserveAspectRatio "xMidYMid meet").

import { svgEl } from "./dom.js";

const KINDS = { 1: "rect", 2: "polygon", 3: "polyline", 4: "circle", 5: "text" };

/** A shape's kind as a word, whether the JSON names it ("rect"), as the enum does
 * ("SHAPE_KIND_RECT") or by number. */
function kindOf(shape) {
  const kind = shape.kind;
  if (typeof kind === "number") return KINDS[kind] || "";
  return String(kind || "")
    .replace(/^SHAPE_KIND_/, "")
    .toLowerCase();
}

function numbers(values) {
  return (values || []).map(Number);
}

function pairs(points) {
  const result = [];
  for (let i = 0; i + 1 < points.length; i += 2) result.push(`${points[i]},${points[i + 1]}`);
  return result.join(" ");
}

/** The scene's view as [x, y, width, height] (absent fields are 0, as proto JSON leaves them out). */
export function viewOf(scene) {
  const view = scene.view || {};
  return [Number(view.x || 0), Number(view.y || 0), Number(view.width || 1), Number(view.height || 1)];
}

/** An SVG path's `d` through positions [[x, y], ...]. */
export function pathData(positions) {
  return positions
    .map(([x, y], i) => `${i ? "L" : "M"}${Math.round(x * 1000) / 1000} ${Math.round(y * 1000) / 1000}`)
    .join(" ");
}

function shapeElement(shape) {
  const kind = kindOf(shape);
  const points = numbers(shape.points);
  const size = Number(shape.size || 0);
  let node;
  if (kind === "rect") {
    node = svgEl("rect", { x: points[0], y: points[1], width: points[2], height: points[3] });
  } else if (kind === "polygon") {
    node = svgEl("polygon", { points: pairs(points) });
  } else if (kind === "polyline") {
    node = svgEl("polyline", { points: pairs(points) });
  } else if (kind === "circle") {
    node = svgEl("circle", { cx: points[0], cy: points[1], r: size });
  } else if (kind === "text") {
    node = svgEl("text", { x: points[0], y: points[1], "font-size": size || undefined, class: "scene-text" });
    node.textContent = String(shape.text || "");
  } else {
    return null;
  }
  // Colours were checked by the service; they are set as attribute values all the same.
  const fillColour = shape.fill || (kind === "text" ? "currentColor" : "none");
  node.setAttribute("fill", kind === "polyline" ? "none" : fillColour);
  if (shape.stroke) {
    node.setAttribute("stroke", shape.stroke);
    const width = Number(shape.stroke_width || 0);
    if (width > 0) node.setAttribute("stroke-width", width);
    else node.setAttribute("class", "hairline");
  }
  const dash = numbers(shape.dash);
  if (dash.length) node.setAttribute("stroke-dasharray", dash.join(" "));
  const opacity = Number(shape.opacity || 0);
  if (opacity > 0 && opacity < 1) node.setAttribute("opacity", opacity);
  if (shape.label) node.append(svgEl("title", { text: shape.label }));
  return node;
}

/** One SVG drawing area showing one environment and its trajectories. */
export class SceneView {
  /** svg: an <svg> element (emptied). */
  constructor(svg) {
    this.svg = svg;
    this.time = 0;
    this.horizon = 0;
    this.agentSize = 1;
    this.moving = []; // [group, track numbers]
    this.markers = []; // [circle, positions]
    this.svg.setAttribute("preserveAspectRatio", "xMidYMid meet");
    this.svg.replaceChildren();
    this.shapes = svgEl("g", { class: "scene-shapes" });
    this.fan = svgEl("g", { class: "fan" });
    this.paths = svgEl("g", { class: "trajectories" });
    this.marks = svgEl("g", { class: "markers" });
    this.svg.append(this.shapes, this.fan, this.paths, this.marks);
  }

  /** Draw a scene's shapes (replacing what was drawn, trajectories too). */
  setScene(scene) {
    const [x, y, width, height] = viewOf(scene);
    this.svg.setAttribute("viewBox", `${x} ${y} ${width} ${height}`);
    this.svg.style.aspectRatio = `${width} / ${height}`; // CSSOM: allowed by the studio's CSP
    this.horizon = Number(scene.horizon || 0);
    this.agentSize = Number(scene.agent_size || 0) || Math.min(width, height) / 30;
    this.moving = [];
    const nodes = [];
    for (const shape of scene.shapes || []) {
      const node = shapeElement(shape);
      if (!node) continue;
      const track = numbers(shape.track);
      if (track.length) {
        const group = svgEl("g", { class: "moving" }, node);
        this.moving.push([group, track]);
        nodes.push(group);
      } else {
        nodes.push(node);
      }
    }
    this.shapes.replaceChildren(...nodes);
    this.fan.replaceChildren();
    this.paths.replaceChildren();
    this.marks.replaceChildren();
    this.markers = [];
    this.setTime(this.time);
  }

  /** Show a picture instead (a world without a scene: the server's PNG). */
  setImage(url, width = 100, height = 100) {
    this.svg.setAttribute("viewBox", `0 0 ${width} ${height}`);
    this.moving = [];
    this.horizon = 0;
    this.shapes.replaceChildren(
      svgEl("image", { href: url, x: 0, y: 0, width, height, preserveAspectRatio: "xMidYMid meet" }),
    );
    this.fan.replaceChildren();
    this.paths.replaceChildren();
    this.marks.replaceChildren();
    this.markers = [];
  }

  _marker(positions, className) {
    const circle = svgEl("circle", { class: className, r: this.agentSize / 2 });
    this.marks.append(circle);
    this.markers.push([circle, positions]);
    this._place(circle, positions);
  }

  _place(circle, positions) {
    if (!positions.length) return;
    const [x, y] = positions[Math.min(this.time, positions.length - 1)];
    circle.setAttribute("cx", x);
    circle.setAttribute("cy", y);
  }

  /** Draw trajectories [{positions, environmentId, id}] (replacing the previous ones); returns
   * their paths in order. */
  setTrajectories(trajectories) {
    this.paths.replaceChildren();
    for (const [circle] of this.markers.filter(([c]) => c.classList.contains("agent"))) circle.remove();
    this.markers = this.markers.filter(([c]) => !c.classList.contains("agent"));
    const paths = [];
    for (const { positions, environmentId, id } of trajectories) {
      const path = svgEl("path", { class: "trajectory", id, "data-environment-id": environmentId });
      path.setAttribute("d", pathData(positions));
      this.paths.append(path);
      paths.push(path);
      if (positions.length) this._marker(positions, "agent");
    }
    return paths;
  }

  /** Draw the fan of posterior samples' trajectories (thin translucent paths); [] clears it. */
  setFan(samples) {
    this.fan.replaceChildren(
      ...samples
        .filter((sample) => (sample.positions || []).length)
        .map((sample) =>
          svgEl(
            "path",
            { class: "sample-trajectory", d: pathData(sample.positions) },
            svgEl("title", { text: sample.label || "posterior sample" }),
          ),
        ),
    );
  }

  /** Show time step t (0..horizon): moving shapes at their offsets, markers at their positions. */
  setTime(t) {
    this.time = Math.max(0, Math.round(t));
    for (const [group, track] of this.moving) {
      const steps = track.length / 2;
      const i = Math.min(this.time, steps - 1);
      group.setAttribute("transform", `translate(${track[2 * i]} ${track[2 * i + 1]})`);
    }
    for (const [circle, positions] of this.markers) this._place(circle, positions);
  }
}
