/* The part of Embree 4's C API (rtcore.h, Apache-2.0) that kernel.c calls, declared here: the
 * embreex wheel ships libembree4 without its headers. Types, enums and function signatures as
 * in Embree 4's headers; the library is loaded by tracer/native (RTLD_GLOBAL) before the kernel.
 */
#ifndef RAYFARM_EMBREE4_H
#define RAYFARM_EMBREE4_H

#include <stddef.h>
#include <stdint.h>

/* ---- Embree 4 ABI (the subset used) ---------------------------------------------------------- */
typedef void *RTCDevice;
typedef void *RTCScene;
typedef void *RTCGeometry;

enum { RTC_GEOMETRY_TYPE_TRIANGLE = 0, RTC_GEOMETRY_TYPE_USER = 120 };
enum { RTC_BUFFER_TYPE_INDEX = 0, RTC_BUFFER_TYPE_VERTEX = 1 };
enum { RTC_FORMAT_UINT3 = 0x5003, RTC_FORMAT_FLOAT3 = 0x9003 };
#define RTC_SCENE_FLAG_ROBUST (1 << 2)
#define RTC_INVALID_GEOMETRY_ID ((unsigned int)-1)
#define RTC_FEATURE_FLAG_ALL 0xffffffffu

typedef struct {
    float org_x, org_y, org_z, tnear;
    float dir_x, dir_y, dir_z, time;
    float tfar;
    unsigned int mask, id, flags;
} RTCRay;

typedef struct {
    float Ng_x, Ng_y, Ng_z, u, v;
    unsigned int primID, geomID;
    unsigned int instID[1];
    unsigned int spare[4]; /* instPrimID where the library has it */
} RTCHit;

typedef struct {
    _Alignas(16) RTCRay ray;
    RTCHit hit;
} RTCRayHit;

/* Packets of 8 rays (rtcIntersect8, rtcOccluded8): the same fields as structs of arrays */
typedef struct {
    float org_x[8], org_y[8], org_z[8], tnear[8];
    float dir_x[8], dir_y[8], dir_z[8], time[8];
    float tfar[8];
    unsigned int mask[8], id[8], flags[8];
} RTCRay8;

typedef struct {
    float Ng_x[8], Ng_y[8], Ng_z[8], u[8], v[8];
    unsigned int primID[8], geomID[8];
    unsigned int instID[1][8];
    unsigned int spare[4][8]; /* instPrimID where the library has it */
} RTCHit8;

typedef struct {
    _Alignas(32) RTCRay8 ray;
    RTCHit8 hit;
} RTCRayHit8;

typedef struct {
    float lower_x, lower_y, lower_z, align0;
    float upper_x, upper_y, upper_z, align1;
} RTCBounds;

typedef struct {
    void *geometryUserPtr;
    unsigned int primID;
    unsigned int timeStep;
    RTCBounds *bounds_o;
} RTCBoundsFunctionArguments;

typedef struct {
    int *valid;
    void *geometryUserPtr;
    unsigned int primID;
    void *context;
    RTCRayHit *rayhit; /* N = 1: an RTCRayHitN of one ray has RTCRayHit's layout */
    unsigned int N;
    unsigned int geomID;
} RTCIntersectFunctionNArguments;

typedef struct {
    int *valid;
    void *geometryUserPtr;
    unsigned int primID;
    void *context;
    RTCRay *ray;
    unsigned int N;
    unsigned int geomID;
} RTCOccludedFunctionNArguments;

typedef struct {
    int *valid;
    void *geometryUserPtr;
    void *context;
    RTCRay *ray; /* tfar holds the candidate's distance while the filter runs */
    RTCHit *hit;
    unsigned int N;
} RTCFilterFunctionNArguments;

typedef struct {
    int flags;
    unsigned int feature_mask;
    void *context;
    void *filter;
    void *callback; /* intersect (or occluded) callback in arguments: unused */
} RTCQueryArguments;   /* RTCIntersectArguments and RTCOccludedArguments share this layout */

typedef void (*BoundsFn)(const RTCBoundsFunctionArguments *);
typedef void (*IntersectFn)(const RTCIntersectFunctionNArguments *);
typedef void (*OccludedFn)(const RTCOccludedFunctionNArguments *);
typedef void (*FilterFn)(const RTCFilterFunctionNArguments *);

RTCDevice rtcNewDevice(const char *config);
ptrdiff_t rtcGetDeviceProperty(RTCDevice device, int prop); /* ssize_t */
void rtcReleaseDevice(RTCDevice device);
int rtcGetDeviceError(RTCDevice device);
RTCScene rtcNewScene(RTCDevice device);
void rtcCommitScene(RTCScene scene);
void rtcReleaseScene(RTCScene scene);
void rtcSetSceneFlags(RTCScene scene, int flags);
RTCGeometry rtcNewGeometry(RTCDevice device, int type);
void *rtcSetNewGeometryBuffer(RTCGeometry geometry, int type, unsigned int slot, int format,
                              size_t byteStride, size_t itemCount);
void rtcSetGeometryUserPrimitiveCount(RTCGeometry geometry, unsigned int count);
void rtcSetGeometryUserData(RTCGeometry geometry, void *ptr);
void rtcSetGeometryBoundsFunction(RTCGeometry geometry, BoundsFn bounds, void *userPtr);
void rtcSetGeometryIntersectFunction(RTCGeometry geometry, IntersectFn intersect);
void rtcSetGeometryOccludedFunction(RTCGeometry geometry, OccludedFn occluded);
void rtcSetGeometryIntersectFilterFunction(RTCGeometry geometry, FilterFn filter);
void rtcSetGeometryOccludedFilterFunction(RTCGeometry geometry, FilterFn filter);
void rtcCommitGeometry(RTCGeometry geometry);
unsigned int rtcAttachGeometry(RTCScene scene, RTCGeometry geometry);
void rtcReleaseGeometry(RTCGeometry geometry);
void rtcIntersect1(RTCScene scene, RTCRayHit *rayhit, RTCQueryArguments *args);
void rtcOccluded1(RTCScene scene, RTCRay *ray, RTCQueryArguments *args);
void rtcIntersect8(const int *valid, RTCScene scene, RTCRayHit8 *rayhit, RTCQueryArguments *args);
void rtcOccluded8(const int *valid, RTCScene scene, RTCRay8 *ray, RTCQueryArguments *args);

#endif
