// Helpers shared by the bridge's translation units: progress adapter, exception translation,
// streams over memory.
#pragma once
#include "cadmesh-occt/src/bridge.rs.h"

#include <Message.hxx>
#include <Message_Messenger.hxx>
#include <Message_ProgressIndicator.hxx>
#include <Message_ProgressScope.hxx>
#include <Standard_Failure.hxx>
#include <TCollection_ExtendedString.hxx>

#include <atomic>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <streambuf>
#include <string>

namespace cadmesh {

// Forwards OCCT progress to the Rust sink and lets the sink stop the work (cancellation or an
// overrun time budget). OCCT calls Show() under its own lock but UserBreak() from any thread,
// so the Rust side is thread-safe.
class SinkProgress : public Message_ProgressIndicator {
 public:
  SinkProgress(const ProgressSink& sink, const char* phase) : sink_(sink), phase_(phase) {}
  Standard_Boolean UserBreak() override {
    if (stopped_.load(std::memory_order_relaxed)) return Standard_True;
    if (sink_.should_stop()) {
      stopped_.store(true, std::memory_order_relaxed);
      return Standard_True;
    }
    return Standard_False;
  }
  void Show(const Message_ProgressScope&, const Standard_Boolean) override {
    sink_.report(GetPosition(), rust::Str(phase_));
  }
  bool stopped() const { return stopped_.load(std::memory_order_relaxed); }

 private:
  const ProgressSink& sink_;
  const char* phase_;
  std::atomic<bool> stopped_{false};
};

// Thrown when the progress said stop (cancelled, or a time budget ran out). The bridge's entry
// points catch it and answer with `stopped = true` in their result, so Rust learns of a stop
// from a flag, never from an error's text. Deliberately not a std::exception: nothing on the
// way out may mistake it for a failure and catch it as one.
struct Stopped {};

// The message of an OCCT exception, with its type name when the message is empty.
inline std::string failure_message(const Standard_Failure& e) {
  std::string msg = e.GetMessageString() ? e.GetMessageString() : "";
  std::string type = e.DynamicType()->Name();
  if (msg.empty()) return type;
  return type + ": " + msg;
}

// OCCT's default messenger prints translation statistics to stdout, which would corrupt a
// command's output (`inspect --json`) and a worker's pipe; errors reach Rust as exceptions.
inline void silence_occt_messages() {
  static std::once_flag once;
  std::call_once(once, []() {
    const Handle(Message_Messenger)& messenger = Message::DefaultMessenger();
    Message_SequenceOfPrinters printers = messenger->Printers();
    for (Message_SequenceOfPrinters::Iterator it(printers); it.More(); it.Next()) {
      messenger->RemovePrinter(it.Value());
    }
  });
}

// Runs `body`, turning OCCT exceptions into std::runtime_error for cxx.
template <typename F>
auto guarded(const char* what, F&& body) -> decltype(body()) {
  silence_occt_messages();
  try {
    return body();
  } catch (const Standard_Failure& e) {
    throw std::runtime_error(std::string(what) + ": OCCT raised " + failure_message(e));
  } catch (const std::bad_alloc&) {
    throw std::runtime_error(std::string(what) + ": out of memory");
  }
}

// A read-only, seekable streambuf over a caller's buffer: no copy of the file.
class MemoryBuf : public std::streambuf {
 public:
  MemoryBuf(const uint8_t* data, size_t size) {
    char* p = const_cast<char*>(reinterpret_cast<const char*>(data));
    setg(p, p, p + size);
  }

 protected:
  pos_type seekoff(off_type off, std::ios_base::seekdir dir, std::ios_base::openmode) override {
    char* target = dir == std::ios_base::beg ? eback() + off : dir == std::ios_base::cur ? gptr() + off : egptr() + off;
    if (target < eback() || target > egptr()) return pos_type(off_type(-1));
    setg(eback(), target, egptr());
    return pos_type(target - eback());
  }
  pos_type seekpos(pos_type pos, std::ios_base::openmode mode) override {
    return seekoff(off_type(pos), std::ios_base::beg, mode);
  }
};

inline rust::Vec<uint16_t> utf16(const TCollection_ExtendedString& s) {
  rust::Vec<uint16_t> out;
  out.reserve(s.Length());
  const Standard_ExtString chars = s.ToExtString();
  for (int i = 0; i < s.Length(); ++i) out.push_back(static_cast<uint16_t>(chars[i]));
  return out;
}

}  // namespace cadmesh
