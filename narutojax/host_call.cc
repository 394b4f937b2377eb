// Host calls from compiled programs through the XLA FFI (narutojax/host_call.py says why and how).
//
// One handler, NarutojaxHostCall: its operands and results are passed on, as data pointers, to one
// dispatcher that Python sets (a ctypes callback, which takes the GIL itself); the attribute "kind"
// says which registered host function runs. Nothing process-specific is baked into the program, so
// JAX's persistent compilation cache can keep programs that call the host (it refuses programs
// with jax.pure_callback / io_callback, whose callbacks are addresses in the HLO).
#include <atomic>
#include <cstdint>
#include <string>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

// (kind, number of operands, operand data, number of results, result data) -> 0 on success
using Dispatch = int (*)(int64_t, int64_t, void**, int64_t, void**);

static std::atomic<Dispatch> g_dispatch{nullptr};
static thread_local std::string g_error;

extern "C" void narutojax_host_call_set_dispatch(Dispatch fn) { g_dispatch.store(fn); }
extern "C" void narutojax_host_call_set_error(const char* message) { g_error = message ? message : ""; }

static ffi::Error HostCallImpl(int64_t kind, ffi::RemainingArgs args, ffi::RemainingRets rets) {
  Dispatch dispatch = g_dispatch.load();
  if (dispatch == nullptr) return ffi::Error::Internal("narutojax host call: no dispatcher is set");
  std::vector<void*> in(args.size()), out(rets.size());
  for (size_t i = 0; i < args.size(); ++i) {
    auto buffer = args.get<ffi::AnyBuffer>(i);
    if (buffer.has_error()) return buffer.error();
    in[i] = buffer->untyped_data();
  }
  for (size_t i = 0; i < rets.size(); ++i) {
    auto buffer = rets.get<ffi::AnyBuffer>(i);
    if (buffer.has_error()) return buffer.error();
    out[i] = (*buffer)->untyped_data();
  }
  g_error.clear();
  if (dispatch(kind, static_cast<int64_t>(in.size()), in.data(), static_cast<int64_t>(out.size()), out.data()) != 0)
    return ffi::Error::Internal(g_error.empty() ? std::string("narutojax host call failed") : g_error);
  return ffi::Error::Success();
}

XLA_FFI_DEFINE_HANDLER_SYMBOL(NarutojaxHostCall, HostCallImpl,
                              ffi::Ffi::Bind().Attr<int64_t>("kind").RemainingArgs().RemainingRets());
