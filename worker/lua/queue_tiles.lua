-- Queue tiles t0 .. t1-1 of a new job (create_job calls this batch by batch, so no one call
-- holds Redis for a huge job). The rectangles as tracer.tiles.tile_grid numbers them (and as
-- reconcile.lua recomputes them): row-major, ceil(width / size) columns, clipped at the right
-- and bottom edges. Returns the number queued.
local tiles = KEYS[1]
local job, rev, scene, width, height, size, t0, t1 = unpack(ARGS)
width, height, size = tonumber(width), tonumber(height), tonumber(size)
local cols = math.ceil(width / size)
for t = tonumber(t0), tonumber(t1) - 1 do
  local x0 = (t % cols) * size
  local y0 = math.floor(t / cols) * size
  redis.call('XADD', tiles, '*', 'job', job, 'rev', rev, 'tile', t, 'x0', x0, 'y0', y0,
             'x1', math.min(x0 + size, width), 'y1', math.min(y0 + size, height), 'scene', scene)
end
return tonumber(t1) - tonumber(t0)
