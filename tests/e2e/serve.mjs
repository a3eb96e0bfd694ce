// The app served by `uavloc serve` for the end-to-end tests.
import { spawn } from "node:child_process";

// `uavloc serve --scene dir` on a free port: the process and a promise of its URL.
export function serve(bin, dir) {
  const child = spawn(bin, ["serve", "--port", "0", "--scene", dir], { stdio: ["ignore", "pipe", "inherit"], detached: true });
  const url = new Promise((resolve, reject) => {
    let out = "";
    child.stdout.on("data", (d) => {
      out += d;
      const m = out.match(/http:\/\/[^\s]+/);
      if (m) resolve(m[0]);
    });
    child.on("exit", (c) => reject(new Error(`uavloc serve exited with ${c}`)));
    setTimeout(() => reject(new Error("uavloc serve printed no URL in 20 s")), 20000);
  });
  return { child, url };
}
