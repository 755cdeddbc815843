"""The HTTP face: REST under /api, WebSockets, auth and roles."""
