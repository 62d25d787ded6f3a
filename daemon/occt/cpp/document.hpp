// An XCAF document that is closed on every exit path.
#pragma once
#include <TDocStd_Document.hxx>
#include <XCAFApp_Application.hxx>

#include <mutex>

namespace cadmesh {

// XCAFApp_Application is a process-wide singleton whose document list is not thread-safe.
inline std::mutex& app_mutex() {
  static std::mutex m;
  return m;
}

// Owns an XCAF document and closes it on every exit path, so a long-running process does not
// accumulate documents.
class ScopedDocument {
 public:
  ScopedDocument() {
    std::lock_guard<std::mutex> lock(app_mutex());
    XCAFApp_Application::GetApplication()->NewDocument("MDTV-XCAF", doc_);
  }
  ~ScopedDocument() {
    std::lock_guard<std::mutex> lock(app_mutex());
    try {
      if (!doc_.IsNull() && doc_->IsOpened()) XCAFApp_Application::GetApplication()->Close(doc_);
    } catch (...) {
    }
  }
  ScopedDocument(const ScopedDocument&) = delete;
  ScopedDocument& operator=(const ScopedDocument&) = delete;
  const Handle(TDocStd_Document) & get() const { return doc_; }

 private:
  Handle(TDocStd_Document) doc_;
};

}  // namespace cadmesh
