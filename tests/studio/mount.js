// Mounts Studio's App with one layout, kept in memory, and no other state: a fresh app for each test.
"use strict";

const LAYOUT_ID = "lira";

function memoryLayoutStorage(layout) {
  const layouts = new Map([[layout.id, layout]]);
  return {
    list: async () => [...layouts.values()],
    get: async (_namespace, id) => layouts.get(id),
    put: async (_namespace, saved) => {
      layouts.set(saved.id, saved);
      return saved;
    },
    delete: async (_namespace, id) => {
      layouts.delete(id);
    },
    importLayouts: async () => {},
  };
}

function memoryAppConfiguration() {
  const values = new Map();
  return {
    get: (key) => values.get(key),
    set: async (key, value) => {
      values.set(key, value);
    },
    addChangeListener: () => {},
    removeChangeListener: () => {},
  };
}

async function mount() {
  const data = await (await fetch("/layout.json")).json();
  const layout = {
    id: LAYOUT_ID,
    name: "lira-hw",
    permission: "CREATOR_WRITE",
    baseline: { data, savedAt: undefined },
    working: undefined,
    syncInfo: undefined,
  };
  await initI18n();
  const app = React.createElement(App, {
    deepLinks: [window.location.href],
    appConfiguration: memoryAppConfiguration(),
    dataSources: [new FoxgloveWebSocketDataSourceFactory()],
    layoutStorage: memoryLayoutStorage(layout),
    extensionLoaders: [],
    enableGlobalCss: true,
  });
  ReactDOM.render(app, document.getElementById("root"));
}

mount();
