-- Re-queue the tiles of a live job that are neither committed nor in its stream (e.g. lost with
-- Redis's last second of AOF), and hand a complete job to the assembler. Returns the number
-- re-queued. The rectangles are recomputed here as tracer.tiles.tile_grid numbers them:
-- row-major, ceil(width / size) columns, clipped at the right and bottom edges.
local job_key, done_key, tiles, assemble, wake = unpack(KEYS)
local job = ARGS[1]

local status = redis.call('HGET', job_key, 'status')
if status ~= 'queued' and status ~= 'rendering' then return 0 end
local total = tonumber(redis.call('HGET', job_key, 'tiles_total'))
local rev = redis.call('HGET', job_key, 'revision')
local width = tonumber(redis.call('HGET', job_key, 'width'))
local height = tonumber(redis.call('HGET', job_key, 'height'))
local size = tonumber(redis.call('HGET', job_key, 'tile_size'))
local scene = redis.call('HGET', job_key, 'scene')
local have = {}
for _, t in ipairs(redis.call('SMEMBERS', done_key)) do have[tonumber(t)] = true end
-- a lost stream (or one without its group) comes back with the group; BUSYGROUP is fine
pcall(redis.call, 'XGROUP', 'CREATE', tiles, GROUP, '0', 'MKSTREAM')
for _, e in ipairs(redis.call('XRANGE', tiles, '-', '+')) do
  local f = e[2]
  for i = 1, #f, 2 do if f[i] == 'tile' then have[tonumber(f[i + 1])] = true end end
end
local cols = math.ceil(width / size)
local added = 0
local done = redis.call('SCARD', done_key)
for t = 0, total - 1 do
  if not have[t] then
    local x0 = (t % cols) * size
    local y0 = math.floor(t / cols) * size
    redis.call('XADD', tiles, '*', 'job', job, 'rev', rev, 'tile', t, 'x0', x0, 'y0', y0,
               'x1', math.min(x0 + size, width), 'y1', math.min(y0 + size, height),
               'scene', scene)
    added = added + 1
  end
end
if done >= total and redis.call('SADD', assemble, job) == 1 then wake_assembler(wake, job) end
return added
