-- Re-queue the tiles of a live job that are neither committed nor in its stream (e.g. lost with
-- Redis's last second of AOF), and hand a complete job to the assembler. The rectangles are
-- recomputed here as tracer.tiles.tile_grid numbers them: row-major, ceil(width / size)
-- columns, clipped at the right and bottom edges.
-- Bounded: a call looks at no more than `budget` stream entries and tile indices together, so a
-- huge job never holds Redis for long. When SCARD(done) + XLEN(stream) covers every tile (the
-- usual case: a tile is in exactly one of them) nothing can be missing and the call is O(1);
-- otherwise a pass walks the stream (the tiles it holds go to the `seen` set), then the tile
-- indices, over as many calls as it takes, keeping its place in the `scan` hash (revision,
-- phase, cursor). Returns {re-queued, examined}.
local job_key, done_key, tiles, assemble, wake, scan, seen = unpack(KEYS)
local job, budget = ARGS[1], tonumber(ARGS[2])

local status = redis.call('HGET', job_key, 'status')
if not is_live(status) then
  redis.call('UNLINK', scan, seen)
  return {0, 0}
end
local total = tonumber(redis.call('HGET', job_key, 'tiles_total'))
local rev = redis.call('HGET', job_key, 'revision')
local width = tonumber(redis.call('HGET', job_key, 'width'))
local height = tonumber(redis.call('HGET', job_key, 'height'))
local size = tonumber(redis.call('HGET', job_key, 'tile_size'))
local scene = redis.call('HGET', job_key, 'scene')
local pre = redis.call('HGET', job_key, 'prepass') or ''  -- the prepass results' digest
if redis.call('HGET', job_key, 'probe') == 'pending' then
  -- the tiles are queued by the probe's worker, by cost; only the probe itself can be lost
  pcall(redis.call, 'XGROUP', 'CREATE', tiles, GROUP, '0', 'MKSTREAM')
  if redis.call('XLEN', tiles) > 0 then return {0, 0} end
  redis.call('XADD', tiles, '*', 'job', job, 'rev', rev, 'tile', -1, 'x0', 0, 'y0', 0,
             'x1', width, 'y1', height, 'scene', scene, 'pass', 0, 'prog', 0)
  return {1, 1}
end
local pass = 1  -- the pass its tiles render now
local prog = redis.call('HGET', job_key, 'progressive') or '0'
if prog == '1' then
  pass = tonumber(redis.call('HGET', job_key, 'pass')) + 1
end
local done = redis.call('SCARD', done_key)
if done >= total then
  redis.call('UNLINK', scan, seen)
  if redis.call('SADD', assemble, job) == 1 then wake_assembler(wake, job) end
  return {0, 0}
end
-- a lost stream (or one without its group) comes back with the group; BUSYGROUP is fine
pcall(redis.call, 'XGROUP', 'CREATE', tiles, GROUP, '0', 'MKSTREAM')
if redis.call('HGET', scan, 'rev') ~= rev then  -- no pass under way (or one of another revision)
  redis.call('UNLINK', scan, seen)
  if done + redis.call('XLEN', tiles) >= total then return {0, 0} end
  redis.call('HSET', scan, 'rev', rev, 'phase', 'stream', 'cursor', '-')
end
local phase = redis.call('HGET', scan, 'phase')
local cursor = redis.call('HGET', scan, 'cursor')
local examined, added = 0, 0
if phase == 'stream' then
  local entries = redis.call('XRANGE', tiles, cursor, '+', 'COUNT', budget)
  for _, e in ipairs(entries) do
    local f = e[2]
    for i = 1, #f, 2 do if f[i] == 'tile' then redis.call('SADD', seen, f[i + 1]) end end
  end
  examined = #entries
  if #entries < budget then
    phase, cursor = 'tiles', '0'
  else
    cursor = '(' .. entries[#entries][1]  -- exclusive: after the last entry read
  end
  redis.call('HSET', scan, 'phase', phase, 'cursor', cursor)
end
if phase == 'tiles' and examined < budget then
  local cols = math.ceil(width / size)
  local t0 = tonumber(cursor)
  local t1 = math.min(total, t0 + budget - examined)
  for t = t0, t1 - 1 do
    if redis.call('SISMEMBER', done_key, t) == 0 and redis.call('SISMEMBER', seen, t) == 0 then
      local x0 = (t % cols) * size
      local y0 = math.floor(t / cols) * size
      redis.call('XADD', tiles, '*', 'job', job, 'rev', rev, 'tile', t, 'x0', x0, 'y0', y0,
                 'x1', math.min(x0 + size, width), 'y1', math.min(y0 + size, height),
                 'scene', scene, 'pass', pass, 'prog', prog, 'pre', pre)
      added = added + 1
    end
  end
  examined = examined + (t1 - t0)
  if t1 >= total then
    redis.call('UNLINK', scan, seen)  -- the pass is over
  else
    redis.call('HSET', scan, 'cursor', t1)
  end
end
return {added, examined}
