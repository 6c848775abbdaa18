-- The samples of rf:history of the last since_ms milliseconds (by Redis's clock), with the
-- farm's running totals now, read in one step: {now ms, tiles_done, rays, {entries}}. Not
-- prefixed with lib.lua (worker/history.py's own script).
local history, stats = KEYS[1], KEYS[2]
local since_ms = tonumber(ARGV[1])
local t = redis.call('TIME')
local now = tonumber(t[1]) * 1000 + math.floor(tonumber(t[2]) / 1000)
local v = redis.call('HMGET', stats, 'tiles_done', 'rays')
local rows = redis.call('XRANGE', history, string.format('%d', now - since_ms), '+')
return {now, v[1] or '0', v[2] or '0', rows}
