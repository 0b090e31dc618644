// The dashboard's link to the 3D monitor (GET /api/monitor): one link, or one per worker.

import { $, api } from "./dashboard_api.js";

/** The 3D monitor: one link, or on several workers one per worker (each shows its own sessions). */
export async function loadMonitor() {
  try {
    const m = await api("/api/monitor");
    if (!m || !m.url) return;
    const links = m.workers && m.workers.length > 1 ? m.workers : [{ url: m.url }];
    const many = links.length > 1;
    const link = (a, w, i) => {
      a.href = w.url;
      a.textContent = many ? `${i ? "" : "3D monitor "}${i + 1}/${links.length} (${w.live} live)` : "3D monitor";
      a.title = many ? `worker ${w.worker}: each worker's monitor shows the sessions it runs` : "";
      return a;
    };
    link($("monitor-link"), links[0], 0).classList.remove("hidden");
    $("monitor-more").replaceChildren(...links.slice(1).map((w, i) => {
      const a = document.createElement("a");
      a.target = "_blank";
      a.rel = "noopener";
      return link(a, w, i + 1);
    }));
  } catch { /* no monitor on this server: no link */ }
}
