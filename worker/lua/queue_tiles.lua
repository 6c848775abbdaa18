-- Queue tiles of a job: `list` is their indices, comma-separated, in the order workers take them
-- (create_job's row order, the probe's or the pass before's most expensive first). The
-- rectangles as tracer.tiles.tile_grid numbers them (and as reconcile.lua recomputes them):
-- row-major, ceil(width / size) columns, clipped at the right and bottom edges. `pass` is the
-- pass the tasks render (1 for a job that is not progressive; `prog` 1 for one that is). With `check` = 1 the job must be
-- live at revision `rev` (a probe or a pass queueing after the job was created: a cancelled
-- job's stream must not come back), and idle workers are woken (an event on rf:events).
-- Returns the number queued.
local tiles, job_key, farm_events = KEYS[1], KEYS[2], KEYS[3]
local job, rev, scene, width, height, size, pass, prog, check, list = unpack(ARGS)
if check == '1' then
  if not is_live(redis.call('HGET', job_key, 'status'))
      or redis.call('HGET', job_key, 'revision') ~= rev then
    return 0
  end
end
width, height, size = tonumber(width), tonumber(height), tonumber(size)
-- the digest of the job's prepass results (worker/schedule.py): the World its tiles need
local pre = ''
if check == '1' then pre = redis.call('HGET', job_key, 'prepass') or '' end
local cols = math.ceil(width / size)
local n = 0
for s in string.gmatch(list, '[^,]+') do
  local t = tonumber(s)
  local x0, y0, x1, y1 = 0, 0, width, height  -- tile -1, the cost probe: the whole image
  if t >= 0 then
    x0, y0 = (t % cols) * size, math.floor(t / cols) * size
    x1, y1 = math.min(x0 + size, width), math.min(y0 + size, height)
  end
  redis.call('XADD', tiles, '*', 'job', job, 'rev', rev, 'tile', t, 'x0', x0, 'y0', y0,
             'x1', x1, 'y1', y1, 'scene', scene, 'pass', pass, 'prog', prog, 'pre', pre)
  n = n + 1
end
if check == '1' and n > 0 then  -- idle workers wait on the farm's events: these wake them
  redis.call('XADD', farm_events, 'MAXLEN', '~', EVENTS_MAXLEN, '*', 'type', 'tiles', 'job', job,
             'pass', pass, 'tiles', n)
end
return n
