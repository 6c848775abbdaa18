-- Remove a finished job and all its data. Its scene goes too once no job uses it: the scene
-- then expires after grace_ms (0: at once), so that a submit which stored the same scene a
-- moment ago keeps it (create_job persists it again). A job from before the scene's job set
-- (not in it) leaves the scene alone. Returns 1, or 0 if the job is live or unknown.
local job_key, tiles, done, pixels, events, scan, seen, jobs, finished, scene_key, refs,
      owner_jobs, owner_live, tile_log, errors, fails, blocked = unpack(KEYS)
local job, grace_ms = ARGS[1], tonumber(ARGS[2])

local status = redis.call('HGET', job_key, 'status')
if not status or is_live(status) then return 0 end
redis.call('UNLINK', job_key, tiles, done, pixels, events, scan, seen, tile_log, errors, fails,
           blocked)
for i = 18, #KEYS do redis.call('UNLINK', KEYS[i]) end  -- a progressive job's states, the costs
redis.call('ZREM', jobs, job)
redis.call('ZREM', finished, job)
redis.call('ZREM', owner_jobs, job)
redis.call('SREM', owner_live, job)
if redis.call('SREM', refs, job) == 1 and redis.call('SCARD', refs) == 0 then
  if grace_ms > 0 then
    redis.call('PEXPIRE', scene_key, grace_ms)
  else
    redis.call('UNLINK', scene_key)
  end
end
return 1
