// The keyboard table (web/keyboard.json): which key moves which stick axis, each axis's ramp,
// and the levelling on release the server applies. Defined once, read here, by the server
// (server/keyboard.py) and by the simulated keyboard pilots (core/keyboard.py).

async function load() {
  try {
    const response = await fetch(new URL("./keyboard.json", import.meta.url));
    if (!response.ok) throw new Error(`HTTP ${response.status}`);
    return [Object.freeze(await response.json()), null];
  } catch (err) {
    return [null, `the keyboard table /static/keyboard.json could not be loaded (${err.message}); reload the page`];
  }
}

/** The table, or null with `keyboardError` saying why (the page shows it; the keys do nothing then). */
export const [KEYBOARD, keyboardError] = await load();
