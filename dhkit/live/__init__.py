"""A live session's composition: server, view and input in one process (session), the plant at sea (at_sea), the
client programs of input and view (clients) and the checks of their options (options). The top layer: it sits
above net, viz, sim, control and fmi; nothing under dhkit imports it, cli/ does."""
