// Site search for pages opened from disk (file://).
//
// Material for MkDocs runs its search in a Web Worker, and browsers refuse `new Worker(url)` on a
// page opened from disk. There, and only there, this file replaces `Worker` with a stand-in that
// runs the worker's script in a hidden iframe of the page and passes messages the way a worker
// does: the page calls `postMessage(data)` and listens for "message" events; the script listens for
// "message" events on its global object and answers with its global `postMessage`. Messages are
// copied (structured clone), as between a page and a worker. Served over http(s), nothing changes.
//
// mkdocs.yml lists it in extra.polyfills under a name that contains "iframe-worker": Material's
// offline plugin adds a shim of its own from a CDN unless such a polyfill is listed already.
(function () {
  "use strict";
  if (location.protocol !== "file:") {
    return;
  }

  function loadScript(doc, src) {
    return new Promise(function (resolve, reject) {
      const script = doc.createElement("script");
      script.src = src;
      script.onload = function () { resolve(); };
      script.onerror = function () { reject(new Error("could not load " + src)); };
      (doc.head || doc.documentElement).appendChild(script);
    });
  }

  function copy(scope, data) {
    return typeof scope.structuredClone === "function" ? scope.structuredClone(data) : data;
  }

  class FrameWorker extends EventTarget {
    constructor(url) {
      super();
      this.onmessage = null;
      this.onerror = null;
      this._queue = [];
      this._ready = false;
      const src = new URL(String(url), document.baseURI).href;
      const frame = document.createElement("iframe");
      frame.setAttribute("aria-hidden", "true");
      frame.tabIndex = -1;
      frame.style.display = "none";
      (document.body || document.documentElement).appendChild(frame);
      this._frame = frame;
      const scope = frame.contentWindow;
      const doc = frame.contentDocument;
      // the script's side: what it posts reaches the page; importScripts loads in order
      scope.postMessage = (data) => {
        const message = copy(window, data);
        setTimeout(() => this._emit("message", new MessageEvent("message", { data: message })), 0);
      };
      scope.importScripts = function (...urls) {
        return urls.reduce(
          (done, each) => done.then(() => loadScript(doc, new URL(String(each), src).href)),
          Promise.resolve()
        );
      };
      loadScript(doc, src).then(
        () => {
          this._ready = true;
          this._queue.splice(0).forEach((data) => this._deliver(data));
        },
        (error) => this._emit("error", new ErrorEvent("error", { message: error.message, error: error }))
      );
    }

    postMessage(data) {
      if (this._ready) {
        this._deliver(data);
      } else {
        this._queue.push(data);
      }
    }

    terminate() {
      this._queue = [];
      this._frame.remove();
    }

    _deliver(data) {
      const scope = this._frame.contentWindow;
      if (!scope) {
        return;  // terminated
      }
      const message = copy(scope, data);
      setTimeout(() => scope.dispatchEvent(new scope.MessageEvent("message", { data: message })), 0);
    }

    _emit(type, event) {
      const handler = this["on" + type];
      if (typeof handler === "function") {
        handler.call(this, event);
      }
      this.dispatchEvent(event);
    }
  }

  window.Worker = FrameWorker;
})();
