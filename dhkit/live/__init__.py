"""A live session's composition: the parts of run, view, serve and plc-sim put together (plant at sea,
compensator, swing feed). It sits above sim, control, fmi and net; nothing below imports it."""
