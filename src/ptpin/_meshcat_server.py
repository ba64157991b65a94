"""A meshcat server bound to the loopback interface only (run as a subprocess).

meshcat's own server binds its ZeroMQ socket to 127.0.0.1 but its web server
to every interface; this one forces 127.0.0.1 for both and prints the two
URLs on its first lines, as ``meshcat-server`` does.
"""

from __future__ import annotations

import tornado.web
from meshcat.servers.zmqserver import ZMQWebSocketBridge

_listen = tornado.web.Application.listen


def _loopback_listen(self, port, address="", **kwargs):
    return _listen(self, port, address="127.0.0.1", **kwargs)


def main() -> None:
    tornado.web.Application.listen = _loopback_listen  # type: ignore[method-assign]
    bridge = ZMQWebSocketBridge(host="127.0.0.1")
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    bridge.run()


if __name__ == "__main__":
    main()
