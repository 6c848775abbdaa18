-- Reset the entry's idle time (the lease) if the consumer still owns it. Returns 1, or 0 when
-- the tile is no longer the consumer's.
local tiles = KEYS[1]
local entry, consumer = unpack(ARGS)

if owner(tiles, entry) ~= consumer then return 0 end
redis.call('XCLAIM', tiles, GROUP, consumer, 0, entry, 'JUSTID')
return 1
