-- Un-commit the tiles of a live job whose pixels are missing (in the done set, not in the
-- pixels hash): they leave the done set, tiles_done drops, and the job is live again for the
-- workers (rf:active) and no longer complete (rf:assemble); the reconciler then re-queues them.
-- Returns how many were un-committed.
local job_key, done_key, pixels_key, assemble, active = unpack(KEYS)
local job = ARGS[1]

local status = redis.call('HGET', job_key, 'status')
if not is_live(status) then return 0 end
local n = 0
for i = 2, #ARGS do
  local t = ARGS[i]
  if redis.call('HEXISTS', pixels_key, t) == 0 and redis.call('SREM', done_key, t) == 1 then
    n = n + 1
  end
end
if n > 0 then
  redis.call('HINCRBY', job_key, 'tiles_done', -n)
  redis.call('SREM', assemble, job)
  redis.call('ZADD', active, redis.call('HGET', job_key, 'priority'), job)
end
return n
