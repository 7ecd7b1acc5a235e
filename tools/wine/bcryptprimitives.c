/* A stand-in for Windows' bcryptprimitives.dll, which Debian 12's Wine 8.0 lacks and which
 * Rust's standard library (1.78 and later) imports for ProcessPrng, its random-number source.
 * Only for running our Windows build under Wine in CI (tools/windows_check.sh): a real
 * Windows 10 or 11 has this DLL. ProcessPrng fills the buffer from RtlGenRandom
 * (advapi32's SystemFunction036), which Wine has. */
#include <windows.h>

BOOLEAN WINAPI SystemFunction036(PVOID buffer, ULONG length);

__declspec(dllexport) BOOL WINAPI ProcessPrng(PBYTE data, SIZE_T len)
{
    while (len > 0) {
        ULONG n = len > 0x7fffffff ? 0x7fffffff : (ULONG)len;
        if (!SystemFunction036(data, n))
            return FALSE;
        data += n;
        len -= n;
    }
    return TRUE;
}
