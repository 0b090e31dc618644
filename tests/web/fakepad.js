// Fake standard-mapping gamepad for Playwright (add_init_script). The test drives it
// through window.__pad = {axes: [4 numbers], buttons: [17 booleans]} and calls
// window.__padConnect() to dispatch gamepadconnected, as a real pad does after a press.
(() => {
  const state = { axes: [0, 0, 0, 0], buttons: new Array(17).fill(false), connected: false,
                  id: "Fake Pad (STANDARD GAMEPAD Vendor: 0000 Product: 0000)", mapping: "standard" };
  window.__pad = state;
  const t0 = performance.now();
  const snapshot = () => ({
    id: state.id, index: 0, connected: true, mapping: state.mapping,
    timestamp: performance.now() - t0,
    axes: state.axes.slice(),
    buttons: state.buttons.map((p) => ({ pressed: !!p, touched: !!p, value: p ? 1 : 0 })),
    vibrationActuator: null,
  });
  Object.defineProperty(Navigator.prototype, "getGamepads", {
    configurable: true,
    value: function () { return state.connected ? [snapshot(), null, null, null] : [null, null, null, null]; },
  });
  window.__padConnect = () => {
    state.connected = true;
    const ev = new Event("gamepadconnected");
    Object.defineProperty(ev, "gamepad", { value: snapshot() });
    window.dispatchEvent(ev);
  };
})();
